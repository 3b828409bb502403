"""`python -m cbfsac_cli`: the same as the `cbfsac` command."""

from cbfsac_cli.cli.launch import main

main()
