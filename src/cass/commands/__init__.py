"""One module per ``cass`` subcommand (see :mod:`cass.cli`)."""
