"""Discrete-time control laws for the MAGLEV.  No MuJoCo here: a controller sees numbers."""

if __name__ != "maglev.controllers":  # the checkout's folder imported by its own name: a second copy of every class
    raise ImportError(f"import maglev.controllers, not {__name__}: the folder controllers/ is maglev.controllers")
