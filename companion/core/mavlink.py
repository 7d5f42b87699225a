"""The single place pymavlink is imported from, with MAVLink 2 forced on."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["mavlink2", "mavutil"]
