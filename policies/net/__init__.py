"""The network: its torch-free description (:mod:`.netspec`), the torch modules (:mod:`.network`)
and the Stable-Baselines3 glue (:mod:`.model`)."""
