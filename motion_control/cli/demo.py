"""``demo``: the main job. (For now the pybullet run without ROS.)"""

from __future__ import annotations

import sys

from motion_control.cli import demo_offline


def main(argv: list[str] | None = None) -> int:
    return demo_offline.main(argv)


if __name__ == "__main__":
    sys.exit(main())
