"""Simulating a run: its settings (``config``), the controller designed for it (``build``,
``design``, ``registry``), the loop that steps controller and twin together (``loop``,
``stepper``, ``batch``), and how a run ends (``status``, ``errors``, ``runner``)."""

if __name__ != "maglev.sim":  # the checkout's folder imported by its own name: a second copy of every class
    raise ImportError(f"import maglev.sim, not {__name__}: the folder sim/ is maglev.sim")
