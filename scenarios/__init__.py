"""Experiments on the twin: the paper's scenarios, their metrics, figures, report and CLI."""
