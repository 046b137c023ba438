"""A plant FMU exported with pythonfmu (a third-party exporter), for the mapping tests.

:func:`build_vendor_plant` runs ``python -m pythonfmu build`` on ``VendorPlant.py`` (one
arm mode of the CmmPlant physics, its own names and units: see that file).
:data:`BUILTIN_EQUIVALENT` are the CmmPlant parameters under which the built-in plant has
the same physics: modes 2-4 and the direction mode switched off, no noise (mode 1 at the
arm extension 1 is the vendor plant's mode: 15 Hz, participation 0.77).
"""

import subprocess
import sys
from pathlib import Path

__all__ = ["SCRIPT", "BUILTIN_EQUIVALENT", "VENDOR_MAPPING_YAML", "build_vendor_plant"]

SCRIPT = Path(__file__).resolve().parent / "VendorPlant.py"

BUILTIN_EQUIVALENT = {
    "mode2_participation_extended": 0.0,
    "mode3_participation_extended": 0.0,
    "mode4_participation_extended": 0.0,
    "direction_mode_participation": 0.0,
    "accelerometer_noise_std": 0.0,
}

#: The scenario's plant section for the vendor plant (indent 2 under ``plant:``).
VENDOR_MAPPING_YAML = """\
  mapping:
    motor_torque: tau_in
    motor_speed: {variable: omega_rpm, scale: 0.10471975511965977}
    accelerometer: {variable: acc_out, scale: 0.001}
    carriage_position: {variable: x_mm, scale: 0.001}
    carriage_velocity: v_carriage
    arm_extension: null
  parameters:
    offset_mV: 50.0
    gamma_mode: 0.77
"""


def build_vendor_plant(out_dir):
    """Export ``VendorPlant.fmu`` into ``out_dir`` with pythonfmu; return its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(SCRIPT), "-d", str(out_dir)],
                   check=True, capture_output=True, text=True, cwd=out_dir)
    return out_dir / "VendorPlant.fmu"
