"""Experiments on the twin: the paper's scenarios, their metrics, figures, report and CLI."""

if __name__ != "maglev.scenarios":  # the checkout's folder imported by its own name: a second copy of every class
    raise ImportError(f"import maglev.scenarios, not {__name__}: the folder scenarios/ is maglev.scenarios")
