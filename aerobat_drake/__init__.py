"""aerobat_drake: a Drake model of the Aerobat morphing-wing flapping robot and its collocation controller."""
