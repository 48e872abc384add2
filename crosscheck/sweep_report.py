"""The pictures of a sweep (PNG) and its self-contained HTML page (figures embedded).

* :func:`campbell_chart` — frozen frequencies over the cycle's range (band min..max, line at
  the cycle mean) against the swept parameter, the crank harmonics ``k * Omega``, the
  crossings marked;
* :func:`floquet_chart` — the largest Floquet multiplier, the unit circle, unstable ranges;
* :func:`peak_chart` — the steady peak of the coupler midpoint: uncontrolled, controlled,
  Exudyn;
* :func:`nrmse_chart` — the NRMSE of each native variant against Exudyn, with the 1 % and 5 %
  levels.

A two-parameter sweep draws one line per value of its second parameter.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from crosscheck.figures import plt, save
from crosscheck.outputs import write_atomic
from crosscheck.sweep import SPEED_KEY, STEP_TOLERANCE, TRUST_LEVELS


def _label(tab: dict, row: dict, base: str) -> str:
    return base if tab["row_key"] is None else f"{base}, {tab['row_key']}={row['value']:g}"


def _legend(ax) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def campbell_chart(tab: dict, found: dict, harmonics: int, path: Path) -> Path:
    """Campbell diagram of the sweep's first row (see the module doc)."""
    x = np.asarray(tab["x"], float)
    row, f = tab["rows"][0], found["rows"][0]
    fig, ax = plt.subplots(figsize=(8, 5))
    lo, mean, hi = row["frozen_min"], row["frozen_mean"], row["frozen_max"]
    for j in range(mean.shape[1]):
        ax.fill_between(x, lo[:, j], hi[:, j], alpha=0.25, color=f"C{j}", lw=0)
        ax.plot(x, mean[:, j], color=f"C{j}", lw=1.2, label=f"mode {j + 1} (band: range over the cycle)")
    rpm = np.asarray(row["rpm"], float)
    top = 1.1 * np.nanmax(hi) if np.any(np.isfinite(hi)) else 1.0
    for k in range(1, harmonics + 1):
        ax.plot(x, k * rpm / 60.0, "k-", lw=0.5, alpha=0.6)
        ax.annotate(f"{k}Ω", (x[-1], min(k * rpm[-1] / 60.0, top)), fontsize=7, ha="left", va="center")
    for c in f["campbell_crossings"]:
        ax.plot(c["x"], c["frequency_hz"], "rx", ms=6)
    if f["campbell_crossings"]:
        ax.plot([], [], "rx", label="crossing (cycle-mean frequency)")
    ax.set_ylim(0, top)
    ax.set_xlabel(tab["x_key"] + (" (rpm)" if tab["x_key"] == SPEED_KEY else ""))
    ax.set_ylabel("frequency (Hz)")
    ax.set_title(_label(tab, row, "Campbell diagram: frozen frequencies and crank harmonics k·Ω"), fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    return save(fig, path)


def floquet_chart(tab: dict, found: dict, path: Path) -> Path:
    """Largest Floquet multiplier per case against the swept parameter."""
    x = np.asarray(tab["x"], float)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (row, f) in enumerate(zip(tab["rows"], found["rows"])):
        for case, ls in (("uncontrolled", ":"), ("controlled", "-")):
            mu = row[f"floquet_{case}"]
            if np.any(np.isfinite(mu)):
                ax.plot(x, mu, ls, color=f"C{i}", marker=".", ms=3, label=_label(tab, row, case))
            for r in f["unstable"].get(case, []):
                ax.axvspan(r["from"], r["to"], color="r", alpha=0.15, lw=0)
        bad = np.isin(x, f["step_unconverged"])
        if np.any(bad):
            ax.plot(x[bad], row["floquet_uncontrolled"][bad], "o", mfc="none", mec="r", ms=7,
                    label=_label(tab, row, f"doubling the step changes |μ| by > {STEP_TOLERANCE:g}"))
    ax.axhline(1.0, color="r", lw=0.8, ls="--", label="|μ| = 1 (stability limit)")
    ax.set_xlabel(tab["x_key"])
    ax.set_ylabel("largest Floquet multiplier |μ|")
    ax.set_title("Floquet stability (shaded: unstable)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, path)


def peak_chart(tab: dict, path: Path) -> Path:
    """Steady peak of the coupler midpoint (X and Y) against the swept parameter."""
    x = np.asarray(tab["x"], float)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j, (ax, axis) in enumerate(zip(axes, "xy")):
        for i, row in enumerate(tab["rows"]):
            for name, key, ls in (("native uncontrolled", f"peak_uncontrolled_{axis}", ":"),
                                  ("native controlled", f"peak_controlled_{axis}", "-"),
                                  ("Exudyn uncontrolled (stiffness damping)", f"peak_exudyn_{axis}", "--")):
                y = row[key]
                if np.any(np.isfinite(y)):
                    ax.semilogy(x, y * 1e3, ls, color=f"C{i}", marker=".", ms=3, label=_label(tab, row, name))
        ax.set_ylabel(f"steady peak {axis.upper()} (mm)")
        ax.grid(alpha=0.3, which="both")
        _legend(ax)
    axes[-1].set_xlabel(tab["x_key"])
    axes[0].set_title("coupler midpoint, steady peak of the elastic response", fontsize=10)
    return save(fig, path)


def _variant_label(v: str) -> str:
    """A native variant (its ``model.geometric_stiffness``) as the charts name it."""
    return "plain KED (no geometric stiffness)" if v == "none" else f"geometric stiffness {v}"


def nrmse_chart(tab: dict, path: Path) -> Path:
    """NRMSE (worse of X and Y) of each native variant against Exudyn."""
    x = np.asarray(tab["x"], float)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, row in enumerate(tab["rows"]):
        for j, (v, err) in enumerate(row["nrmse"].items()):
            ax.semilogy(x, err * 100, ["-", "--", ":"][j % 3], color=f"C{i}", marker=".", ms=3,
                        label=_label(tab, row, _variant_label(v)))
    for lvl in TRUST_LEVELS:
        ax.axhline(lvl * 100, color="gray", lw=0.7, ls="--")
    ax.set_xlabel(tab["x_key"])
    ax.set_ylabel("NRMSE vs Exudyn (%)")
    ax.set_title("model-form error of the native variants (coupler midpoint, max of X and Y)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return save(fig, path)


def figures(tab: dict, found: dict, harmonics: int, out: Path) -> list[Path]:
    """Write the sweep's PNG figures that its data supports."""
    made = []
    if tab["rows"][0]["frozen_mean"].size:
        made.append(campbell_chart(tab, found, harmonics, out / "campbell.png"))
    if any(np.any(np.isfinite(r["floquet_uncontrolled"])) or np.any(np.isfinite(r["floquet_controlled"]))
           for r in tab["rows"]):
        made.append(floquet_chart(tab, found, out / "floquet.png"))
    made.append(peak_chart(tab, out / "peak.png"))
    if any(r["nrmse"] for r in tab["rows"]):
        made.append(nrmse_chart(tab, out / "nrmse.png"))
    return made


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _table(head: list[str], rows: list[list]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


def html_page(summary: dict, tab: dict, found: dict, images: list[Path]) -> str:
    """One self-contained HTML page: the figures embedded as data URIs, and the tables."""
    parts = [f"<h1>flexlink sweep: {html.escape(', '.join(summary['params']))}</h1>",
             f"<p>{len(summary['points'])} points ({summary['counts']['ok']} ok, "
             f"{summary['counts']['failed']} failed); solver {summary['spec']['solver']}, "
             f"control {summary['spec']['control']}.</p>"]
    for img in images:
        data = base64.b64encode(Path(img).read_bytes()).decode()
        parts.append(f'<figure><img alt="{img.stem}" src="data:image/png;base64,{data}">'
                     f"<figcaption>{img.stem}</figcaption></figure>")
    for row, f in zip(tab["rows"], found["rows"]):
        tag = "" if tab["row_key"] is None else f" ({tab['row_key']} = {row['value']:g})"
        parts.append(f"<h2>Campbell crossings{tag}</h2>")
        parts.append(_table(["mode", "harmonic k", tab["x_key"], "rpm", "frequency (Hz)"],
                            [[c["mode"], c["harmonic"], c["x"], c["rpm"], c["frequency_hz"]]
                             for c in f["campbell_crossings"]]))
        parts.append(f"<h2>Unstable ranges (largest Floquet multiplier above 1){tag}</h2>")
        parts.append(_table(["case", "from", "to", "max |μ|"],
                            [[case, r["from"], r["to"], r["max_abs"]]
                             for case, rs in f["unstable"].items() for r in rs]) if any(f["unstable"].values())
                     else "<p>none: every point is stable</p>")
        if f["step_unconverged"]:
            parts.append(f"<p>Floquet multiplier not converged in the time step (doubling it changes |μ| by "
                         f"more than {STEP_TOLERANCE:g}) at {tab['x_key']} = "
                         f"{', '.join(f'{v:g}' for v in f['step_unconverged'])}: refine --subintervals.</p>")
        if f["trusted_up_to"]:
            parts.append(f"<h2>Model-form error within a level up to{tag}</h2>")
            parts.append(_table(["native variant"] + [f"NRMSE ≤ {lvl:.0%}" for lvl in TRUST_LEVELS],
                                [[v] + [t[f"{lvl:g}"] for lvl in TRUST_LEVELS] for v, t in f["trusted_up_to"].items()]))
        parts.append(f"<h2>Points{tag}</h2>")
        cols = ["floquet_uncontrolled", "step_change", "floquet_controlled", "peak_uncontrolled_x", "peak_uncontrolled_y",
                "peak_controlled_x", "peak_controlled_y", "max_voltage_V", "saturated_fraction",
                "peak_exudyn_x", "peak_exudyn_y"]
        cols = [c for c in cols if np.any(np.isfinite(row[c]))]
        nv = list(row["nrmse"])
        parts.append(_table([tab["x_key"], "status"] + cols + [f"nrmse {v}" for v in nv] + ["error"],
                            [[tab["x"][i], row["status"][i]] + [float(row[c][i]) for c in cols]
                             + [float(row["nrmse"][v][i]) for v in nv] + [row["error"][i]]
                             for i in range(len(tab["x"]))]))
    style = ("body{font-family:sans-serif;max-width:1000px;margin:auto}table{border-collapse:collapse;"
             "font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}")
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>flexlink sweep</title>"
            f"<style>{style}</style></head><body>{''.join(parts)}</body></html>\n")


def write_report(summary: dict, tab: dict, found: dict, harmonics: int, out: Path) -> list[Path]:
    """Write the PNG figures and ``sweep.html``; return their paths."""
    images = figures(tab, found, harmonics, out)
    page = out / "sweep.html"
    write_atomic(page, html_page(summary, tab, found, images))
    return images + [page]
