"""``python -m deformap`` runs the command line."""

from deformap.cli.app import main

main()
