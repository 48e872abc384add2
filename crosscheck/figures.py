"""PNG figures in the paper's style (Figs. 3 and 4) and the cross-check plots."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from crosscheck.outputs import write_atomic  # noqa: E402

STYLES = {"crank": "-.", "coupler": "-", "follower": ":"}


def save(fig, path: Path) -> Path:
    """Save a figure as PNG atomically and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    write_atomic(Path(path), buf.getvalue())
    return Path(path)


def fig3_response(time, uncontrolled, controlled, path: Path, title: str = "") -> Path:
    """Fig. 3: X (a) and Y (b) elastic response of the coupler midpoint, mm vs s.

    `uncontrolled`, `controlled`: arrays (n, 2) in metres or None; dotted = uncontrolled,
    solid = controlled, as in the paper.
    """
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for j, (ax, lab) in enumerate(zip(axes, ("(a) X direction", "(b) Y direction"))):
        if uncontrolled is not None:
            ax.plot(time, uncontrolled[:, j] * 1e3, "k:", lw=1.2, label="uncontrolled")
        if controlled is not None:
            ax.plot(time, controlled[:, j] * 1e3, "k-", lw=1.0, label="controlled")
        ax.set_ylabel("response (mm)")
        ax.set_title(lab, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path)


def fig4_voltages(time, voltages, links, limit, path: Path, title: str = "") -> Path:
    """Fig. 4: actuator input voltages, V vs s, with the actuator limit."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, link in enumerate(links):
        ax.plot(time, voltages[:, i], "k" + STYLES.get(link, "-"), lw=1.0, label=link)
    ax.axhline(limit, color="r", lw=0.6, ls="--")
    ax.axhline(-limit, color="r", lw=0.6, ls="--", label=f"limit +-{limit:g} V")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("voltage (V)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    if title:
        ax.set_title(title, fontsize=10)
    return save(fig, path)
