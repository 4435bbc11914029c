"""Reports for people and robots: the per-run page, trends over work objects, the robots' own formats."""
