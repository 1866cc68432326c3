"""console: one small module per `impress` subcommand."""
