"""The ``wheelsim`` command line: one module per command, dispatched from :mod:`app.cli.main`."""
