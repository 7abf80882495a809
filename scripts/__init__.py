"""Command-line programs of aerobat_drake (installed as console scripts; each is a thin `main()`)."""
