"""`python -m strasnet.cli`: the `strasnet` command."""

from strasnet.cli import main

main()
