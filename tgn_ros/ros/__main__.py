"""``python -m tgn_ros.ros [--ros-args ...]``: the prediction node (``tgn_node``)."""
import sys

from .entry import main

sys.exit(main())
