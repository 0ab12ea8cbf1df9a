"""The ``nanoflie`` command line, one module per command."""
