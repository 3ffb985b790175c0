"""The ``rumpl`` command-line tool: one module per subcommand."""
