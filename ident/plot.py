"""Figures of an identification run: order over time (paper Fig. 5) and the
two-step-ahead prediction against the data (Fig. 6)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from cmmvib.cosim.errors import OutputError  # noqa: E402

__all__ = ["plot_identification"]


def plot_identification(result, output, output_name, path, output_unit="V"):
    """Write the two-panel figure of an identification run to ``path``.

    Parameters
    ----------
    result : SeriesResult
    output : array_like
        The measured output, one value per sample of ``result``.
    output_name : str
        Name of the output signal, for the axis label.
    path : str or pathlib.Path
        Image file; the format follows the suffix (png, pdf, svg).
    output_unit : str
        Unit of the output signal, for the axis label.

    Returns
    -------
    pathlib.Path
        The written file.
    """
    from pathlib import Path

    figure, (order_axis, output_axis) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    order_axis.step(result.time_s, result.orders, where="post", color="tab:blue")
    order_axis.set_ylabel("selected order [-]")
    order_axis.set_ylim(0, int(np.max(result.orders)) + 1)
    order_axis.set_title("On-line order determination")
    order_axis.grid(True, alpha=0.3)
    output_axis.plot(result.time_s, np.asarray(output, dtype=float), color="black", lw=0.8,
                     label="measured")
    output_axis.plot(result.time_s, result.predictions, color="tab:orange", lw=1.0,
                     label="two-step-ahead prediction")
    output_axis.set_ylabel(f"{output_name} [{output_unit}]")
    output_axis.set_xlabel("time [s]")
    output_axis.set_title(f"Two-step-ahead prediction (NRMSE {result.two_step_nrmse:.3g})")
    output_axis.grid(True, alpha=0.3)
    output_axis.legend(loc="upper right")
    figure.tight_layout()
    try:
        figure.savefig(path)
    except OSError as exc:
        raise OutputError.from_os_error(path, exc, option="the figure") from None
    except (RuntimeError, ValueError) as exc:  # a format whose writer is missing or refuses
        raise OutputError(path, str(exc), option="the figure") from None
    finally:
        plt.close(figure)
    return Path(path)
