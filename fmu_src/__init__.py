"""C sources of the FMUs (a package only so that they install with the Python code)."""
