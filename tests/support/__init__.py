"""Helpers the tests own (and the benchmarks that soak what the tests sample)."""


def load_script(relative: str):
    """The repository's script at ``relative`` (``docs/readme_numbers.py``) as a module: the
    scripts that keep the docs are run by path, not installed."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # a dataclass looks its module up there
    spec.loader.exec_module(module)
    return module
