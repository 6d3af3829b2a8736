from insgnss_cli.commands.cli import entry

entry()
