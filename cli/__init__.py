"""The command-line tools: ``idenet-tag`` (cli.tag) and ``idenet`` (cli.main)."""
