"""The policies' commands: argument parsing and one call into the library each."""
