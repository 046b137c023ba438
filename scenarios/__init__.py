"""The built-in scenarios, installed with cmmvib so that ``cmmvib run`` works anywhere.

``paper_table2.yaml`` is the default of ``cmmvib run``: the paper's nominal case.
"""

from importlib.resources import files

__all__ = ["DEFAULT_SCENARIO", "builtin_scenario"]

#: File name of the scenario ``cmmvib run`` runs when given none.
DEFAULT_SCENARIO = "paper_table2.yaml"


def builtin_scenario(name=DEFAULT_SCENARIO):
    """Path of a built-in scenario file (a real file: the package is installed unzipped)."""
    path = files(__name__) / name
    if not path.is_file():
        available = sorted(p.name for p in files(__name__).iterdir() if p.name.endswith(".yaml"))
        raise FileNotFoundError(f"no built-in scenario {name!r}; available: {', '.join(available)}")
    return str(path)
