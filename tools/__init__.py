"""The project's maintenance scripts: the README's numbers from the results, the tutorials executed."""
