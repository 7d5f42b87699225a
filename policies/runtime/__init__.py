"""Torch-free inference: the shipped weights, the runner and its engines, their float64 reference.
The ``torch`` backend is the one part that imports torch, and only when it runs."""
