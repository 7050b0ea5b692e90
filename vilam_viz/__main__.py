"""`python -m vilam_viz` runs the CLI."""

from vilam_viz.cli import main

main()
