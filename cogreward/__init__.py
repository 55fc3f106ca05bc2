"""The ``cogreward`` command line: one entry point with a subcommand per stage."""
