"""ament_python package motion_control: ``colcon build`` on ROS 2 Jazzy, ``pip install`` elsewhere."""

from glob import glob

from setuptools import setup

PACKAGE = "motion_control"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE, f"{PACKAGE}.core", f"{PACKAGE}.core.laws", f"{PACKAGE}.ros",
              f"{PACKAGE}.bag", f"{PACKAGE}.cli", "sim_bridge"],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="motion_control developers",
    maintainer_email="motion-control@example.com",
    description="Classic robot-arm motion-control laws as a ROS 2 torque controller.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller = motion_control.cli.entry:controller",
            "sim = motion_control.cli.entry:sim",
            "send_trajectory = motion_control.cli.entry:send_trajectory",
            "task_to_joint = motion_control.cli.entry:task_to_joint",
            "sim_and_controller = motion_control.cli.entry:sim_and_controller",
            "record = motion_control.cli.entry:record",
            "replay = motion_control.cli.entry:replay",
            "report = motion_control.cli.entry:report",
            "param = motion_control.cli.entry:param",
            "demo = motion_control.cli.entry:demo",
        ],
    },
)
