"""Figures: non-interactive backend, fixed sizes, PNG and PDF without timestamps."""
from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg", force=False)

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

FIGURE_DPI = 150
FIGURE_FORMATS: tuple[str, ...] = ("png", "pdf")
#: Metadata keys cleared so that the bytes depend only on the drawing.
_PNG_METADATA = {"Software": None}
_PDF_METADATA = {"Creator": None, "Producer": None, "CreationDate": None, "ModDate": None}


def new_figure(width_in: float, height_in: float, **subplot_kw) -> tuple[Figure, object]:
    """A figure of fixed size (inches) with ``plt.subplots`` axes, using constrained layout."""
    fig, axes = plt.subplots(figsize=(width_in, height_in), layout="constrained", **subplot_kw)
    return fig, axes


def render_figure(fig: Figure, fmt: str) -> bytes:
    """Bytes of ``fig`` in ``fmt`` (``png`` or ``pdf``) at :data:`FIGURE_DPI`, no timestamps.

    The canvas size is the figure's own (no ``bbox_inches='tight'``), so sizes are fixed.
    """
    if fmt not in FIGURE_FORMATS:
        raise ValueError(f"figure format {fmt!r} not supported: expected one of {FIGURE_FORMATS}")
    buffer = io.BytesIO()
    metadata = _PNG_METADATA if fmt == "png" else _PDF_METADATA
    with matplotlib.rc_context({"svg.hashsalt": "graspsr", "pdf.compression": 6}):
        fig.savefig(buffer, format=fmt, dpi=FIGURE_DPI, metadata=metadata)
    return buffer.getvalue()
