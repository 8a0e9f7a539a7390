"""matplotlib with the non-interactive Agg backend, imported where a picture is drawn.

matplotlib is a heavy import (about a second): the drawing modules import it through
``pyplot()`` inside their functions, so commands that draw nothing never load it.
"""
from __future__ import annotations


def pyplot():
    """``matplotlib.pyplot`` with the Agg backend selected first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
