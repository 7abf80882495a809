"""Command-line programs of aerobat_drake (installed as console scripts; each is a thin `main()`, decorated
with `aerobat_drake_scripts.cli.command` so that bad input ends it with one line on stderr and exit status 2)."""
