"""coupler: scenes, the coupling schedule, transport, processes, output and the `mpsfem` command line."""
__version__ = "0.1.0"
