"""Write a calibrated robot back as the user's own robot file (DH YAML, URDF, UR kinematics).

Formats (``EXPORT_FORMATS``; ``resolve_export_format`` picks one from the file name):

- ``dh``: the description's own convention (standard or modified DH), in its base frame.
  A row gets a ``beta`` key (Hayati's extra rotation Ry(beta)) only where the calibrated
  axes need it (nearly parallel neighbours, a Hayati row of the identification model);
  every other row is a plain DH row. Standard DH: Ry(beta) after the row (Rz Tz Tx Rx Ry).
  Modified DH: beta belongs with the row's alpha and a (alpha_{j-1}, a_{j-1}), Ry(beta)
  before the joint rotation (Rx Tx Ry Rz Tz). The file header says which rows carry beta
  and how.
- ``standard_dh``, ``modified_dh``: that convention.
- ``dh_common_normal``: the alternative for a target without beta: plain standard DH rows
  rebuilt from the calibrated axes with common normals (exact, but nearly parallel axes
  give large d values, stated in the header).
- ``urdf``: for a robot read from a URDF, that URDF with only the chain's joint origins
  corrected; else a URDF of the chain (joint limits with placeholder effort and velocity).
- ``urdf_calibration``: the same, with the joint offsets in ``<calibration rising=...>``
  tags (as ROS robot_calibration writes them) instead of the origins.
- ``ur``: the Universal Robots ``ur_description`` kinematics YAML (``robot.ur``), with the
  robot's own hash.

Lengths mm and angles deg in the DH YAML; m and rad in URDF and the UR file.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from planecal import __version__
from planecal.core.model import Model
from planecal.data.io import write_text
from planecal.errors import InputError
from planecal.output.defaults import EXPORT_FORMATS
from planecal.robot.convert import Conversion
from planecal.robot.describe import RobotDescription, description_to_yaml
from planecal.robot.export import to_description
from planecal.robot.ur import check_ur_hash, description_not_ur, ur_kinematics_yaml
from planecal.robot.urdf import description_to_urdf, patch_urdf, patched_tool

BASE_NOTE = ("base: {xyz: [x, y, z] mm, rpy: [roll, pitch, yaw] deg} (written when not the "
             "identity) is the transform from the robot base frame to frame 0, R = Rz(yaw) "
             "Ry(pitch) Rx(roll) (URDF fixed-axis rpy); a plane does not calibrate the base "
             "frame: the calibrated robot is placed with its first link where the nominal "
             "one is (base, joint 1's offset and d, for modified DH also its alpha and a at "
             "their nominal values; plane touches cannot determine them)")


def resolve_export_format(path: str | None, fmt: str | None, ur_hash: str | None) -> str:
    """The export format from ``--export-format`` or the file name (.urdf -> urdf, else dh)."""
    if path is None:
        raise InputError("--export-format and --ur-hash need --export FILE")
    if ur_hash is not None:
        check_ur_hash(ur_hash)  # before the fit: a bad hash costs nothing (issue 26)
    if fmt is None:
        fmt = "ur" if ur_hash is not None else ("urdf" if path.endswith(".urdf") else "dh")
    if fmt not in EXPORT_FORMATS:
        raise InputError(f"--export-format {fmt}: use one of {', '.join(EXPORT_FORMATS)}")
    if fmt == "ur" and ur_hash is None:
        raise InputError("--export-format ur needs --ur-hash HASH: the robot's own kinematics "
                         "hash (see ur_calibration's output or the driver's log)")
    if ur_hash is not None and fmt != "ur":
        raise InputError("--ur-hash is for --export-format ur")
    if fmt.startswith("urdf") and not path.endswith(".urdf"):
        raise InputError(f"--export {path}: a URDF export needs a .urdf file name")
    if not fmt.startswith("urdf") and path.endswith(".urdf"):
        raise InputError(f"--export {path}: format {fmt} is YAML; give a .yaml file name")
    return fmt


def check_export(fmt: str, robot: Model | RobotDescription) -> None:
    """Refuse, before any work, an export the robot cannot have (InputError): the UR
    kinematics file only for a Universal Robots arm (``robot.ur.description_not_ur``)."""
    if fmt != "ur":
        return
    if robot.n_joints != 6:
        raise InputError(f"--export-format ur: the UR kinematics file has six joints; the "
                         f"robot has {robot.n_joints}")
    why = description_not_ur(robot) if isinstance(robot, RobotDescription) else \
        "it is an identification model, not a robot description"
    if why is not None:
        raise InputError(f"--export-format ur writes ur_description's kinematics file, for "
                         f"Universal Robots arms only; '{robot.name}' is not one: {why}. Use "
                         "--export-format dh (its DH table) or urdf")


def _beta_rows(desc) -> list[int]:
    return [j + 1 for j in range(desc.n_joints) if abs(desc.table[j, 4]) > 0]


def export_robot(path: str, conversion: Conversion, model: Model, *, fmt: str | None = None,
                 ur_hash: str | None = None, span: dict | None = None) -> str:
    """Write ``model`` (the identification model of ``conversion``) to ``path``.

    ``fmt``: one of ``EXPORT_FORMATS`` (default: from the file name). ``span``: the joint
    readings the calibration saw (``identification.trust.touched_span``), written as the
    DH table's ``calibrated_span`` key, or as a comment in URDF and UR files. Returns the
    format.
    """
    fmt = resolve_export_format(path, fmt, ur_hash)
    check_export(fmt, conversion.description)
    conv = conversion
    stamp = f"calibrated by planecal {__version__}"
    if span is not None:
        stamp += ("; calibrated span of the readings (deg, the calibration is claimed only "
                  "inside it): " + ", ".join(
                      f"[{a:.6g}, {b:.6g}]"
                      for a, b in zip(span["min_deg"], span["max_deg"], strict=True)))
    if fmt.startswith("urdf"):
        tags = fmt == "urdf_calibration"
        desc = to_description(conv, model, "general")
        nominal = to_description(conv, conv.model, "general")
        src_desc = conv.description
        if src_desc.convention == "urdf" and src_desc.meta.get("urdf"):
            # URDF input: patch the user's own file (only the chain's joint origins change)
            tool = patched_tool(src_desc.meta["urdf"], src_desc, desc, desc_nominal=nominal)
            note = (f"{stamp}: joint origins of "
                    f"{src_desc.meta['base_link']} -> {src_desc.meta['tip_link']} corrected; "
                    f"probe tool point in {src_desc.meta['tip_link']}: "
                    f"[{', '.join(f'{v:.6f}' for v in tool)}] mm (set tool: to this)")
            if tags:
                note += ("; joint offset corrections in <calibration rising=...> (rad): "
                         "joint position = URDF position + rising")
            write_text(path, patch_urdf(src_desc.meta["urdf"], src_desc, desc,
                                        desc_nominal=nominal, comment=note,
                                        calibration_tags=tags))
            return fmt
        rising = None
        if tags:
            d = desc.offsets - nominal.offsets
            rising = desc.signs * np.array([(v + math.pi) % (2 * math.pi) - math.pi for v in d])
        write_text(path, description_to_urdf(desc, rising=rising, comment=stamp))
        return fmt
    if fmt == "ur":
        desc = to_description(conv, model, "standard_dh", hayati="beta")
        assert ur_hash is not None  # resolve_export_format
        write_text(path, ur_kinematics_yaml(desc, ur_hash, header=(
            f"{stamp}: Universal Robots kinematics (ur_description), lengths m, angles rad.\n"
            "Load it with the xacro argument kinematics_parameters_file (ROS 2 driver: "
            "kinematics_params_file, ROS 1: kinematics_config).\n"
            "Each segment: translate (x, y, z), rotate Rz(yaw) Ry(pitch) Rx(roll), then the "
            "joint rotation about z.\n"
            f"hash: the robot's own ({ur_hash}, given with --ur-hash); the driver compares it "
            "with the robot's and warns when they differ.")))
        return fmt
    convention = conv.description.convention
    if convention not in ("standard_dh", "modified_dh"):
        convention = "standard_dh"
    if fmt in ("standard_dh", "modified_dh"):
        convention = fmt
    notes = [BASE_NOTE, "lengths mm, angles deg; joint angle = sign * reading + theta_offset"]
    if fmt == "dh_common_normal":
        desc = to_description(conv, model, "standard_dh", hayati="common_normal")
        convention = "standard_dh"
        notes.append("plain DH rows without beta, rebuilt from the calibrated axes with common "
                     "normals (exact up to the written decimals); largest |d| "
                     f"{desc.meta.get('max_abs_d', 0.0):.6g} mm (nearly parallel axes meet "
                     "far away: a controller may refuse such a table; then use urdf)")
    else:
        desc = to_description(conv, model, convention, hayati="beta")
    rows = _beta_rows(desc)
    if rows and convention == "modified_dh":
        notes.append(
            f"beta (Hayati's Ry(beta), modified DH: Rx(alpha) Tx(a) Ry(beta) Rz(theta) Tz(d), "
            f"beta with the row's alpha_(j-1) and a_(j-1)) only on row(s) "
            f"{', '.join(map(str, rows))}, whose axes j-1 and j are nearly parallel after "
            "calibration; every other row is plain modified DH. A target without beta: "
            "--export-format dh_common_normal (plain standard DH, exact, large d) or urdf")
    elif rows:
        notes.append(
            f"beta (Hayati's Ry(beta) after the row: Rz Tz Tx Rx Ry) only on row(s) "
            f"{', '.join(map(str, rows))}, whose calibrated axes are nearly parallel to the "
            "next; every other row is plain DH. A target without beta: --export-format "
            "dh_common_normal (plain DH, exact, large d) or urdf")
    else:
        notes.append("plain DH: no row needs a beta")
    if span is not None:
        desc = replace(desc, meta={**desc.meta, "calibrated_span": {
            "min_deg": list(span["min_deg"]), "max_deg": list(span["max_deg"])}})
    write_text(path, description_to_yaml(
        desc, header=f"{stamp}: {convention} in the base frame\n" + "\n".join(notes)))
    return fmt
