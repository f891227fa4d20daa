"""One module per ``rdbev`` subcommand; each defines ``command`` (a click command)."""
