"""Command-line interface: thin subcommands that parse, call the library and print."""
