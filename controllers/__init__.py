"""Discrete-time control laws for the MAGLEV.  No MuJoCo here: a controller sees numbers."""
