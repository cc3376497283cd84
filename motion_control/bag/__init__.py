"""Bags in rosbag2's MCAP layout: ``<name>/<name>_0.mcap`` + ``<name>/metadata.yaml``."""

from motion_control.bag.reader import BagError, BagMessage, read_bag
from motion_control.bag.writer import BagWriter

__all__ = ["BagError", "BagMessage", "BagWriter", "read_bag"]
