"""matplotlib with the non-interactive Agg backend, imported where a picture is drawn.

matplotlib is a heavy import (about a second): the drawing modules import it through
``pyplot()`` inside their functions, so commands that draw nothing never load it.
"""
from __future__ import annotations


def pyplot():
    """``matplotlib.pyplot`` with the Agg backend selected first."""
    import matplotlib  # heavy: loaded on the first picture (module docstring)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after use("Agg"): the backend is chosen on this import

    return plt
