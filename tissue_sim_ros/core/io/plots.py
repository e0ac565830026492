"""Matplotlib figures (headless Agg backend), each written to a PNG path it returns."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: str | Path) -> Path:
    """Lay out, write and close a figure (parent folders created); return the path."""
    plt = _pyplot()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def curves_png(
    path: str | Path,
    title: str,
    xlabel: str,
    ylabel: str,
    lines: Sequence[dict],
    markers: Sequence[dict] = (),
) -> Path:
    """Line plot: each item of ``lines``/``markers`` is ``{x, y, label}`` (markers drawn as dots).

    Returns
    -------
    Path of the PNG written.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=110)
    for ln in lines:
        ax.plot(ln['x'], ln['y'], label=ln['label'], lw=1.6, ls=ln.get('ls', '-'))
    for mk in markers:
        ax.plot(mk['x'], mk['y'], 'o', ms=3.0, mfc='none', label=mk['label'], alpha=0.7)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_png(fig, path)
