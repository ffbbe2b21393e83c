"""The ``hermite-vla`` command line: one module per subcommand, imported on demand."""
