"""The options of 'planecal touches-from-bag': argparse and light constants only.

The run is ``planecal.cli.touches_from_bag``, imported only when the command runs."""

from __future__ import annotations

import argparse

from planecal.core.limits import MAX_BAG_MESSAGES
from planecal.data.defaults import AXES

HELP = ("read a ROS 1 or ROS 2 bag (rosbags package, no ROS installation) and write the "
        "joint positions at each touch as a touch CSV (deg). The bag is streamed in receive "
        f"order with bounded memory (at most {MAX_BAG_MESSAGES.default:.0f} messages on the "
        f"topics read: {MAX_BAG_MESSAGES.env} raises it). Every event that is not kept is "
        "listed with its time and reason.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", metavar="BAG", help="ROS 1 .bag file or ROS 2 bag directory")
    p.add_argument("--joints", required=True, metavar="TOPIC",
                   help="sensor_msgs/JointState topic, e.g. /joint_states")
    p.add_argument("--names", metavar="J1,J2,...",
                   help="joints to write as q1..qn, in chain order; messages are matched by "
                        "name (default: the --robot's joint names, else the one joint set "
                        "the topic carries; refused when it carries several)")
    p.add_argument("--robot", metavar="ROBOT",
                   help="built-in name or robot YAML (DH table with name: keys, or a URDF): "
                        "its joint names set the order, and each touch is scored by its "
                        "distance to its plane under the nominal model (far outliers "
                        "dropped, see --outliers)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--trigger", metavar="TOPIC",
                   help="a touch is a message on this topic (any type; its stamp: a Header, "
                        "a message with a header, a Time; else its bag time)")
    g.add_argument("--wrench", metavar="TOPIC",
                   help="a touch is the force of this geometry_msgs/WrenchStamped topic "
                        "rising above --threshold-n along --axis for --min-contact-s")
    g.add_argument("--still-deg", type=float, metavar="DEG",
                   help="a touch is the robot coming to rest: every joint within DEG for "
                        "--still-s seconds, in a rest of at least --min-dwell-s")
    p.add_argument("--axis", default="z", choices=AXES,
                   help="probe axis in the force sensor frame (default z: the magnitude of "
                        "the z force; --axis=-z or --axis=+z: that signed component)")
    p.add_argument("--threshold-n", type=float, default=5.0, metavar="N",
                   help="contact force threshold, N (default 5; re-armed below half of it)")
    p.add_argument("--min-contact-s", type=float, default=0.05, metavar="S",
                   help="a force edge counts when the force stays above half the threshold "
                        "this long, s (default 0.05: a spike is no contact)")
    p.add_argument("--still-s", type=float, default=0.5, metavar="S",
                   help="rest duration of a --still-deg touch, s (default 0.5)")
    p.add_argument("--min-dwell-s", type=float, metavar="S",
                   help="a rest counts when it lasts this long in all, s (default: --still-s)")
    pl = p.add_mutually_exclusive_group()
    pl.add_argument("--plane", metavar="LABEL", help="plane label of every touch")
    pl.add_argument("--plane-topic", metavar="TOPIC",
                    help="std_msgs/String topic; a touch gets the latest label before it")
    p.add_argument("--time", choices=("header", "bag"), default="header",
                   help="message times: header stamps where set, else the bag time "
                        "(default), or bag (receive) times for every message")
    p.add_argument("--max-gap-s", type=float, default=0.1, metavar="S",
                   help="refuse a touch between joint messages further apart (default 0.1)")
    p.add_argument("--max-speed-deg-s", type=float, default=10.0, metavar="DEG_S",
                   help="refuse a touch while a joint moves faster at it or in the "
                        "--speed-window-s before it, deg/s (default 10: accepts guarded moves "
                        "of a few mm/s, such as plan --program's 5 mm/s)")
    p.add_argument("--speed-window-s", type=float, default=0.1, metavar="S",
                   help="the approach window of the speed gate, s (default 0.1)")
    p.add_argument("--min-gap-s", type=float, default=0.5, metavar="S",
                   help="refuse a touch sooner than this after the previous one (default 0.5)")
    p.add_argument("--window-s", type=float, default=10.0, metavar="S",
                   help="joint history kept while streaming, s: an event stamped longer "
                        "before the newest joint message is refused (default 10)")
    p.add_argument("--outliers", choices=("remove", "report"), default="remove",
                   help="with --robot: 'remove' drops touches far from their plane under the "
                        "nominal model (listed with their times), 'report' only lists them "
                        "(default remove)")
    p.add_argument("--out", required=True, metavar="TOUCHES.csv")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
