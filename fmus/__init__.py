"""The project's FMUs: CmmPlant (X-axis mechanics and accelerometer) and
ServoLoop (velocity servo), written in C, built on first use.

>>> from cmmvib.fmus import ensure_built
>>> path = ensure_built("CmmPlant")   # doctest: +SKIP
"""

from cmmvib.fmus.build import MODELS, build_fmu, ensure_built

__all__ = ["MODELS", "build_fmu", "ensure_built"]
