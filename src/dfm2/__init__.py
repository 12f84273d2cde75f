"""dfm2: Don't Fool Me Twice."""
