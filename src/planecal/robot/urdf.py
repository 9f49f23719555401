"""URDF input and output for robot descriptions (``planecal.robot.describe``).

Reading (with yourdfpy): the joint origins between ``base_link`` and ``tip_link``, fixed
joints folded in; each revolute axis ``u`` is turned onto z by a constant rotation folded into
the neighbouring ``F``. Readings are the URDF joint positions (m -> mm on the way in).
Writing: ``description_to_urdf`` writes a new minimal URDF (one revolute joint per joint,
axis z, and a fixed ``probe`` link at the tool point); ``patch_urdf`` writes a calibration
back into the user's own URDF (only the chain's revolute joint origins change; the probe
point in the tip link frame is ``patched_tool``).

Reading a description file that names a URDF is ``planecal.robot.load``.
"""

from __future__ import annotations

import io
import logging
import math
import os
import warnings
from pathlib import Path
from typing import NoReturn
from xml.parsers import expat

import numpy as np

from planecal.core.limits import (
    MAX_JOINTS,
    MAX_URDF_ELEMENTS,
    check_limit,
    read_input_bytes,
)
from planecal.core.names import check_name, one_line, xml_comment
from planecal.errors import InputError
from planecal.robot.describe import (
    FloatArray,
    RobotDescription,
    _limits,
    _signs,
    _vector,
    description_frames,
    rot_x,
    rot_z,
    trans,
    xyz_rpy_from_transform,
)


def rotation_onto_z(u: FloatArray) -> FloatArray:
    """4x4 rotation R with R e_z = u (unit), the smallest such rotation."""
    u = np.asarray(u, dtype=float) / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, u)
    s, c = np.linalg.norm(v), float(z @ u)
    out = np.eye(4)
    if s < 1e-15:
        if c < 0:
            out[:3, :3] = np.diag([1.0, -1.0, -1.0])
        return out
    k = v / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    out[:3, :3] = np.eye(3) + s * kx + (1 - c) * kx @ kx
    return out


def _from_urdf_doc(doc: dict, source: str, name: str, tool: FloatArray,
                   ball: float | None) -> RobotDescription:
    for key in ("base_link", "tip_link"):
        if not isinstance(doc.get(key), str):
            raise InputError(f"{source}: '{key}' must name a link of the URDF")
    if not isinstance(doc["urdf"], str):
        raise InputError(f"{source}: urdf must be a path to a .urdf file")
    path = Path(doc["urdf"])
    if not path.is_absolute() and not source.startswith("<"):
        path = Path(source).parent / path
    desc = description_from_urdf(path, doc["base_link"], doc["tip_link"], tool,
                                 name=name, ball_radius=ball)
    n = desc.n_joints
    signs = _signs(doc, n, source)
    offsets = np.zeros(n)
    if doc.get("joint_offsets") is not None:
        offsets = np.radians(_vector(doc["joint_offsets"], n, f"{source}: joint_offsets"))
    limits = _limits(doc.get("joint_limits"), n, source)
    if limits is None and desc.joint_limits is not None:
        # URDF limits are limits of q = s r + c; turn them into limits of the reading r.
        lo = (desc.joint_limits[:, 0] - offsets) * signs
        hi = (desc.joint_limits[:, 1] - offsets) * signs
        limits = np.column_stack([np.minimum(lo, hi), np.maximum(lo, hi)])
    return RobotDescription(
        name=name, fixed=desc.fixed, signs=signs, offsets=offsets, tool=tool,
        joint_limits=limits, ball_radius=ball, convention="urdf", source=source,
        meta=desc.meta,
    )


URDF_MAX_VALUE = 1e4
"""|origin xyz| (m), |rpy|, |axis| and |limit| (rad) above this are refused."""
_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_VECTORS = {  # (element, attribute): number of values
    ("origin", "xyz"): 3, ("origin", "rpy"): 3, ("axis", "xyz"): 3, ("color", "rgba"): 4,
    ("box", "size"): 3, ("mesh", "scale"): 3,
}
_SCALARS = {
    "limit": ("lower", "upper", "effort", "velocity"), "mass": ("value",),
    "inertia": ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), "cylinder": ("radius", "length"),
    "sphere": ("radius",), "dynamics": ("damping", "friction"),
    "mimic": ("multiplier", "offset"), "safety_controller": (
        "soft_lower_limit", "soft_upper_limit", "k_position", "k_velocity"),
}


def check_urdf_xml(data: bytes, src: str) -> dict:
    """Check the structure of URDF bytes before any parser builds a model from them.

    Refuses (``InputError`` naming the file, the line and the element): a DOCTYPE or entity
    declaration (entities are never expanded or resolved), more elements than
    ``MAX_URDF_ELEMENTS``, a root other than ``<robot>``, a link or joint without a name or
    with a repeated name, a joint without exactly one ``<parent link>`` and ``<child link>``
    naming links of the file, a link that is the child of two joints, a cycle, an unknown
    joint type, and vector or number attributes that are not finite numbers of the right
    count (a zero joint axis too). Returns ``{'links': {name: line}, 'joints': {name:
    {'type', 'parent', 'child', 'line'}}}``.
    """

    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[str] = []
    links: dict[str, int] = {}
    joints: dict[str, dict] = {}
    current: list[dict | None] = [None]
    count = [0]
    cap = MAX_URDF_ELEMENTS.value

    def fail(msg: str, line: int | None = None) -> NoReturn:
        raise InputError(f"{src}:{parser.CurrentLineNumber if line is None else line}: {msg}")

    def refuse_dtd(*_args: object) -> NoReturn:
        fail("a DOCTYPE or entity declaration; URDF needs none, and planecal never expands "
             "or resolves XML entities: remove the <!DOCTYPE ...> block")

    def start(tag: str, attrs: dict) -> None:
        count[0] += 1
        if count[0] > cap:
            fail(f"more than {cap:.0f} XML elements, the limit on {MAX_URDF_ELEMENTS.what}; "
                 f"set {MAX_URDF_ELEMENTS.env} to a larger value to go past it")
        line = parser.CurrentLineNumber
        where = f"<{tag}>"
        if not stack:
            if tag != "robot":
                fail(f"the root element is <{tag}>; a URDF has <robot name=\"...\"> at its root")
        elif stack == ["robot"] and tag in ("link", "joint"):
            nm = attrs.get("name")
            if not nm or not nm.strip():
                fail(f"<{tag}> without a name; give it name=\"...\"")
            if tag == "link":
                if nm in links:
                    fail(f"<link name=\"{nm}\">: the name is used again (first on line "
                         f"{links[nm]}); link names must be unique")
                links[nm] = line
            else:
                if nm in joints:
                    fail(f"<joint name=\"{nm}\">: the name is used again (first on line "
                         f"{joints[nm]['line']}); joint names must be unique")
                jt = attrs.get("type")
                if jt not in _JOINT_TYPES:
                    fail(f"<joint name=\"{nm}\">: type {jt!r} is not one of "
                         f"{', '.join(_JOINT_TYPES)}")
                joints[nm] = {"type": jt, "parent": None, "child": None, "line": line}
                current[0] = joints[nm]
        elif stack == ["robot", "joint"] and tag in ("parent", "child") \
                and current[0] is not None:
            j = current[0]
            jn = next(k for k, v in joints.items() if v is j)
            lk = attrs.get("link")
            if not lk:
                fail(f"<joint name=\"{jn}\">: <{tag}> without link=\"...\"")
            if j[tag] is not None:
                fail(f"<joint name=\"{jn}\">: a second <{tag}>; a joint has one {tag} link")
            j[tag] = lk
        for (el, attr), k in _VECTORS.items():
            if tag == el and attr in attrs:
                vals = attrs[attr].split()
                try:
                    nums = [float(v) for v in vals]
                except ValueError:
                    nums = None
                if nums is None or len(nums) != k or not all(math.isfinite(v) for v in nums):
                    fail(f"{where} {attr}=\"{attrs[attr][:40]}\": expected {k} finite numbers "
                         f"separated by spaces")
                if el in ("origin", "axis") and max(abs(v) for v in nums) > URDF_MAX_VALUE:
                    fail(f"{where} {attr}=\"{attrs[attr][:40]}\": out of range (|value| <= "
                         f"{URDF_MAX_VALUE:g}, m or rad)")
                if el == "axis" and max(abs(v) for v in nums) < 1e-12:
                    fail(f"{where} xyz=\"{attrs[attr][:40]}\": a zero joint axis; give the "
                         "axis direction, e.g. xyz=\"0 0 1\"")
        for attr in _SCALARS.get(tag, ()):
            if attr in attrs:
                try:
                    v = float(attrs[attr])
                except ValueError:
                    v = math.nan
                if not math.isfinite(v):
                    fail(f"{where} {attr}=\"{attrs[attr][:40]}\": expected a finite number")
                if tag == "limit" and attr in ("lower", "upper") and abs(v) > URDF_MAX_VALUE:
                    fail(f"{where} {attr}=\"{attrs[attr][:40]}\": out of range (|value| <= "
                         f"{URDF_MAX_VALUE:g} rad)")
        if tag == "limit" and "lower" in attrs and "upper" in attrs \
                and float(attrs["lower"]) > float(attrs["upper"]):
            fail(f"{where}: lower {attrs['lower']} is above upper {attrs['upper']}")
        stack.append(tag)

    def end(tag: str) -> None:
        stack.pop()
        if tag == "joint" and stack == ["robot"]:
            current[0] = None

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = refuse_dtd
    parser.EntityDeclHandler = refuse_dtd
    parser.ExternalEntityRefHandler = refuse_dtd
    try:
        parser.Parse(data, True)
    except expat.ExpatError as err:
        why = expat.ErrorString(err.code)
        raise InputError(f"{src}:{err.lineno}: not valid XML: {why} (column {err.offset + 1})"
                         ) from err
    except RecursionError as err:  # pragma: no cover - expat is not recursive
        raise InputError(f"{src}: the XML is nested too deeply") from err
    if not links:
        raise InputError(f"{src}: no <link> elements; a URDF lists its links and joints")
    child_of: dict[str, str] = {}
    for jn, j in joints.items():
        for key in ("parent", "child"):
            if j[key] is None:
                raise InputError(f"{src}:{j['line']}: <joint name=\"{jn}\"> has no <{key} "
                                 f"link=\"...\">")
            if j[key] not in links:
                raise InputError(f"{src}:{j['line']}: <joint name=\"{jn}\">: {key} link "
                                 f"'{j[key]}' is not a <link> of the file")
        if j["child"] in child_of:
            raise InputError(f"{src}:{j['line']}: <joint name=\"{jn}\">: link '{j['child']}' "
                             f"is already the child of joint '{child_of[j['child']]}'; a URDF "
                             "is a tree (each link has one parent joint)")
        child_of[j["child"]] = jn
    parent_of = {j["child"]: j["parent"] for j in joints.values()}
    for start_link in parent_of:
        seen = {start_link}
        lk = start_link
        while lk in parent_of:
            lk = parent_of[lk]
            if lk in seen:
                jn = child_of[lk]
                raise InputError(f"{src}:{joints[jn]['line']}: <joint name=\"{jn}\">: the "
                                 f"joints form a cycle through link '{lk}'; a URDF is a tree")
            seen.add(lk)
    return {"links": links, "joints": joints}


def _load_urdf(path: str | os.PathLike):
    """yourdfpy URDF of ``path`` without scene graph or meshes (InputError if unreadable).

    The bytes are checked by ``check_urdf_xml`` first; yourdfpy's log lines and any
    numpy/lxml warnings are kept from the user (the check above says what is wrong).
    """
    src = str(path)
    if not Path(path).exists():
        raise InputError(f"{src}: no such URDF file")
    data = read_input_bytes(path, "a URDF file")
    check_urdf_xml(data, src)  # validate first, before the (slow) yourdfpy import
    try:
        import yourdfpy  # optional dependency: pip install 'planecal[urdf]'
    except ImportError as err:  # pragma: no cover - optional dependency
        raise InputError(f"{path}: reading a URDF needs yourdfpy (pip install yourdfpy)") from err
    logger = logging.getLogger("yourdfpy")
    was = logger.disabled
    logger.disabled = True
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            return yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False,
                                      load_meshes=False, load_collision_meshes=False,
                                      mesh_dir=str(Path(src).parent))
    except Exception as err:  # yourdfpy raises whatever its parsing hits
        raise InputError(f"{src}: cannot read the URDF ({type(err).__name__}: "
                         f"{' '.join(str(err).split())[:120]}); check its <link> and <joint> "
                         "elements") from err
    finally:
        logger.disabled = was


def _chain_joints(urdf, src: str, base_link: str, tip_link: str) -> list:
    """The yourdfpy joints from ``base_link`` to ``tip_link``, in chain order."""
    by_child = {j.child: j for j in urdf.robot.joints}
    links = {lk.name for lk in urdf.robot.links}
    for key, lk in (("base_link", base_link), ("tip_link", tip_link)):
        if lk not in links:
            shown = ", ".join(sorted(links)[:20]) + (", ..." if len(links) > 20 else "")
            raise InputError(f"{src}: {key} '{lk}' is not a link of the URDF "
                             f"(links: {shown})")
    chain = []
    seen = {tip_link}
    link = tip_link
    while link != base_link:
        if link not in by_child:
            raise InputError(f"{src}: tip_link '{tip_link}' does not descend from "
                             f"base_link '{base_link}'")
        j = by_child[link]
        chain.append(j)
        link = j.parent
        if link in seen:  # check_urdf_xml refuses cycles; a safety net for other callers
            raise InputError(f"{src}: joint '{j.name}': the joints form a cycle through link "
                             f"'{link}'; a URDF is a tree")
        seen.add(link)
    check_limit(MAX_JOINTS, len(chain), f"{src}: the chain {base_link} -> {tip_link}")
    chain.reverse()
    return chain


def description_from_urdf(
    path: str | os.PathLike,
    base_link: str,
    tip_link: str,
    tool: FloatArray,
    *,
    name: str | None = None,
    ball_radius: float | None = None,
) -> RobotDescription:
    """Description of the chain ``base_link -> tip_link`` of a URDF (parsed with yourdfpy).

    Revolute and continuous joints become joints (readings = URDF positions, rad); fixed
    joints are folded into the constant transforms; any other joint type is refused.
    Lengths are converted from m to mm; ``tool`` is mm in the ``tip_link`` frame.
    """
    src = str(path)
    urdf = _load_urdf(path)
    chain = _chain_joints(urdf, src, base_link, tip_link)
    fixed: list[FloatArray] = []
    acc = np.eye(4)
    names, limits, axes = [], [], []
    for j in chain:
        origin = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
        origin[:3, 3] *= 1000.0
        if j.type == "fixed":
            acc = acc @ origin
            continue
        if j.type not in ("revolute", "continuous"):
            raise InputError(f"{src}: joint '{j.name}' is {j.type}; only revolute, "
                             "continuous and fixed joints are supported")
        axis = np.array([1.0, 0, 0] if j.axis is None else j.axis, dtype=float)
        if np.linalg.norm(axis) < 1e-12:
            raise InputError(f"{src}: joint '{j.name}' has a zero axis")
        r_axis = rotation_onto_z(axis)
        fixed.append(acc @ origin @ r_axis)
        acc = r_axis.T
        names.append(check_name(j.name, "joint name", src))
        axes.append(axis / np.linalg.norm(axis))
        lim = j.limit
        if j.type == "revolute" and lim is not None and lim.lower is not None \
                and lim.upper is not None:
            limits.append([float(lim.lower), float(lim.upper)])
        else:
            limits.append([-math.inf, math.inf])  # continuous: one turn either way
    if not names:
        raise InputError(f"{src}: no revolute joint between '{base_link}' and '{tip_link}'")
    fixed.append(acc)
    lim_arr = np.array(limits)
    lim_arr = np.where(np.isinf(lim_arr), np.sign(lim_arr) * 2 * math.pi, lim_arr)
    n = len(names)
    return RobotDescription(
        name=name or one_line(urdf.robot.name or Path(src).stem), fixed=np.array(fixed),
        signs=np.ones(n), offsets=np.zeros(n), tool=np.asarray(tool, dtype=float),
        joint_limits=lim_arr,
        ball_radius=ball_radius, convention="urdf", source=src,
        meta={"urdf": src, "joint_names": tuple(names), "axes": np.array(axes),
              "base_link": base_link, "tip_link": tip_link},
    )


DEFAULT_EFFORT = 1000.0
"""Joint effort limit written into a generated URDF (N m). planecal does not know it: a
placeholder that is not 0 (MoveIt and ros2_control treat effort 0 / velocity 0 as a joint
that cannot move); replace it with the datasheet value."""
DEFAULT_VELOCITY = math.pi
"""Joint velocity limit written into a generated URDF (rad/s), a placeholder like
``DEFAULT_EFFORT``."""
GIMBAL_PITCH = math.radians(45.0)
"""A joint origin whose rpy pitch exceeds this is turned about its joint axis (pitch 0)."""


def _about_axis_choice(m: FloatArray) -> float:
    """Angle phi about z with ``m @ Rz(phi)`` of rpy pitch 0, or 0 when the pitch of ``m``
    is already below ``GIMBAL_PITCH`` (rpy far from gimbal lock)."""
    m0, m1 = float(m[2, 0]), float(m[2, 1])
    if abs(m0) <= math.sin(GIMBAL_PITCH) or math.hypot(m0, m1) < 1e-12:
        return 0.0
    phi = math.atan2(-m0, m1)
    alt = phi - math.copysign(math.pi, phi)
    return phi if abs(phi) <= abs(alt) else alt


def description_to_urdf(desc: RobotDescription, name: str | None = None, *,
                        effort: float = DEFAULT_EFFORT, velocity: float = DEFAULT_VELOCITY,
                        rising: FloatArray | None = None, comment: str | None = None) -> str:
    """URDF text of a description: one revolute joint per joint, axis z, and a fixed
    ``probe`` link at the tool point. Lengths in m.

    The written joint positions are the readings: each joint origin is
    ``Rz(-phi_{j-1}) F_{j-1} Rz(offset_j) Rz(phi_j)`` and its axis ``(0, 0, sign_j)``;
    ``phi_j`` turns link j about its own joint axis (which changes nothing in the forward
    kinematics, as it commutes with the joint rotation) so that no origin's rpy comes near
    gimbal lock (pitch within 45 deg; ``phi_j = 0`` where it already is). Joint, base and
    tip link names are kept from a URDF input (``meta``); its original joint axes, link
    frames and fixed links are not (they are folded into the origins).

    Joint limits are the description's (readings, rad) with ``effort`` (N m) and
    ``velocity`` (rad/s), placeholders planecal cannot know (not 0: MoveIt treats a zero
    velocity limit as a joint that cannot move). ``rising`` (n,) rad: joint offsets
    written as ``<calibration rising="..."/>`` instead of into the origins, as ROS
    robot_calibration does: the joint position of this URDF is then the reading plus
    ``rising`` (the driver or robot_state_publisher input must add it).
    """
    n = desc.n_joints
    if not (effort > 0 and velocity > 0):
        raise InputError("URDF effort and velocity limits must be > 0")
    jn = desc.meta.get("joint_names") or tuple(f"joint_{j + 1}" for j in range(n))
    base = desc.meta.get("base_link", "base_link")
    links = [base] + [f"link_{j + 1}" for j in range(n - 1)]
    links.append(desc.meta.get("tip_link", f"link_{n}"))
    robot = name or desc.name
    out = ['<?xml version="1.0"?>', f'<robot name="{_xml(robot)}">']
    given = "given" if desc.joint_limits is not None else "none given: one turn either way"
    note = (f"written by planecal: lengths m, angles rad; joint limits are those of the "
            f"description ({given}), effort {effort:g} N m and velocity {velocity:g} rad/s are "
            "placeholders (planecal does not know them; set your robot's values)")
    if rising is not None:
        note += ("; joint offsets are in <calibration rising=...> (rad): joint position = "
                 "controller reading + rising")
    if comment:
        note += "; " + comment
    out.append(f"  <!-- {xml_comment(note)} -->")
    out += [f'  <link name="{_xml(lk)}"/>' for lk in links] + ['  <link name="probe"/>']

    def origin(t: FloatArray) -> str:
        xyz, rpy = xyz_rpy_from_transform(t)
        return (f'<origin xyz="{" ".join(repr(_zero(float(v) / 1000.0)) for v in xyz)}" '
                f'rpy="{" ".join(repr(_zero(float(v))) for v in rpy)}"/>')

    offsets = np.array(desc.offsets, dtype=float)
    if rising is not None:
        offsets = offsets - desc.signs * np.asarray(rising, dtype=float)
    prev = 0.0
    for j in range(n):
        lo, hi = -2 * math.pi, 2 * math.pi  # URDF needs limits on a revolute joint
        if desc.joint_limits is not None:
            lo, hi = (float(v) for v in desc.joint_limits[j])
        lim = (f'\n    <limit lower="{lo!r}" upper="{hi!r}" effort="{effort!r}" '
               f'velocity="{velocity!r}"/>')
        m = rot_z(-prev) @ desc.fixed[j] @ rot_z(offsets[j])
        phi = _about_axis_choice(m)
        cal = ""
        if rising is not None:
            cal = f'\n    <calibration rising="{_zero(float(rising[j]))!r}"/>'
        out.append(
            f'  <joint name="{_xml(jn[j])}" type="revolute">\n'
            f'    <parent link="{_xml(links[j])}"/>\n    <child link="{_xml(links[j + 1])}"/>\n'
            f'    {origin(m @ rot_z(phi))}\n'
            f'    <axis xyz="0 0 {int(desc.signs[j])}"/>{lim}{cal}\n  </joint>'
        )
        prev = phi
    out.append(f'  <joint name="probe_joint" type="fixed">\n    <parent link="{_xml(links[-1])}"/>'
               f'\n    <child link="probe"/>\n    '
               f'{origin(rot_z(-prev) @ desc.fixed[n] @ trans(*desc.tool))}'
               '\n  </joint>')
    out.append("</robot>")
    return "\n".join(out) + "\n"


def _zero(v: float) -> float:
    """-0.0 and float noise below 1e-15 written as 0.0."""
    return 0.0 if abs(v) < 1e-15 else v


def _xml(s: str) -> str:
    return (str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))


# ---------------------------------------------------------------------------------------
# writing a calibration back into the user's own URDF
# ---------------------------------------------------------------------------------------
_KEEP_MM = 1e-11  # an origin this close to the input's (mm, and rad / 1000) keeps its text
_KEEP_RAD = 1e-14


def _with_signs(desc: RobotDescription, signs: FloatArray) -> RobotDescription:
    """The same chain with the given reading signs: ``Rz(-x) = Rx(pi) Rz(x) Rx(pi)``."""
    fixed = np.array(desc.fixed, dtype=float)
    offsets = np.array(desc.offsets, dtype=float)
    for k in range(desc.n_joints):
        if desc.signs[k] != signs[k]:
            fixed[k] = fixed[k] @ rot_x(math.pi)
            fixed[k + 1] = rot_x(math.pi) @ fixed[k + 1]
            offsets[k] = -offsets[k]
    return RobotDescription(name=desc.name, fixed=fixed, signs=signs, offsets=offsets,
                            tool=desc.tool, convention="general", source=desc.source)


def _after_joints(desc: RobotDescription) -> FloatArray:
    """(n, 4, 4) frame right after each joint rotation at zero readings (base frame, mm)."""
    frames = description_frames(desc, np.zeros((1, desc.n_joints)))[:, 0]
    return np.array([frames[k] @ rot_z(desc.offsets[k]) for k in range(desc.n_joints)])


def _about_z(e: FloatArray) -> FloatArray:
    """The part of a rigid transform that keeps the z axis: Rz(phi) Tz(h), nearest to ``e``."""
    z = rot_z(math.atan2(e[1, 0] - e[0, 1], e[0, 0] + e[1, 1]))
    z[2, 3] = e[2, 3]
    return z


def _inv(t: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def _patch_plan(source_urdf_path, desc_in: RobotDescription, desc_calibrated: RobotDescription,
                desc_nominal: RobotDescription | None, calibration_tags: bool = False):
    """Chain joints of the URDF, new revolute origins {name: 4x4 mm}, tool point (3,) mm,
    and the joint offset changes {name: rad} (left out of the origins when
    ``calibration_tags``)."""
    src = str(source_urdf_path)
    meta = desc_in.meta
    if not all(k in meta for k in ("base_link", "tip_link", "joint_names")):
        raise InputError(f"{src}: the input description was not read from a URDF "
                         "(no base_link / tip_link / joint_names in its meta)")
    urdf = _load_urdf(source_urdf_path)
    chain = _chain_joints(urdf, src, meta["base_link"], meta["tip_link"])
    revolute = [j for j in chain if j.type != "fixed"]
    names = tuple(j.name for j in revolute)
    n = desc_in.n_joints
    if names != tuple(meta["joint_names"]) or len(names) != n:
        raise InputError(f"{src}: its joints {names} between '{meta['base_link']}' and "
                         f"'{meta['tip_link']}' are not those of the description "
                         f"{tuple(meta['joint_names'])}")
    for d, what in ((desc_calibrated, "calibrated"), (desc_nominal, "nominal")):
        if d is not None and d.n_joints != n:
            raise InputError(f"{src}: the {what} description has {d.n_joints} joints, "
                             f"the URDF chain {n}")
    pre: list[FloatArray] = []  # fixed joints before each revolute joint (mm)
    acc = np.eye(4)
    axes = []
    for j in chain:
        origin = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
        origin[:3, 3] *= 1000.0
        if j.type == "fixed":
            acc = acc @ origin
            continue
        pre.append(acc)
        acc = np.eye(4)
        axes.append(rotation_onto_z(np.array([1.0, 0, 0] if j.axis is None else j.axis)))
    tail = acc
    cal = _with_signs(desc_calibrated, desc_in.signs)
    ref = _with_signs(desc_nominal if desc_nominal is not None else desc_calibrated,
                      desc_in.signs)
    m_in, m_ref = _after_joints(desc_in), _after_joints(ref)
    origins: dict[str, FloatArray] = {}
    offsets: dict[str, float] = {}
    k_inv = np.eye(4)  # (patched child frame of the previous joint)^-1 in model terms
    for k in range(n):
        z = _about_z(_inv(m_in[k]) @ m_ref[k])
        dc = cal.offsets[k] - desc_in.offsets[k]  # URDF has no joint offset: rotate the origin
        # the offset change against the reference (nominal) model: a <calibration> rising
        rise = float((cal.offsets[k] - ref.offsets[k] + math.pi) % (2 * math.pi) - math.pi)
        offsets[names[k]] = rise
        turn = rot_z(dc - rise) if calibration_tags else rot_z(dc)
        origins[names[k]] = (_inv(pre[k]) @ k_inv @ cal.fixed[k] @ _inv(z) @ turn
                             @ axes[k].T)
        k_inv = axes[k] @ z
    tool = (_inv(tail) @ k_inv @ cal.fixed[n] @ np.append(cal.tool, 1.0))[:3]
    return revolute, origins, tool, offsets


def patched_tool(source_urdf_path: str | os.PathLike, desc_in: RobotDescription,
                 desc_calibrated: RobotDescription, *,
                 desc_nominal: RobotDescription | None = None) -> FloatArray:
    """(3,) mm: the probe point in the ``tip_link`` frame of ``patch_urdf``'s URDF.

    The tool point is not part of a URDF (it is the description's ``tool`` key); a
    calibration that moves it (d_n, a_n) needs this new value in the description YAML.
    Equal to ``desc_in.tool`` for an uncalibrated model.
    """
    return _patch_plan(source_urdf_path, desc_in, desc_calibrated, desc_nominal)[2]


def patch_urdf(source_urdf_path: str | os.PathLike, desc_in: RobotDescription,
               desc_calibrated: RobotDescription, *,
               desc_nominal: RobotDescription | None = None,
               comment: str | None = None, calibration_tags: bool = False) -> str:
    """The user's own URDF text with calibrated joint origins on ``base_link -> tip_link``.

    Only the ``<origin>`` of the revolute/continuous joints of the chain changes (fixed
    joints, axes, limits, links, meshes, inertials, other branches, transmissions, comments
    and formatting are kept byte for byte). With the URDF joint positions ``q = s r + c``
    of ``desc_in`` (its ``joint_signs`` and ``joint_offsets`` stay valid), the tip link
    carrying ``patched_tool(...)`` follows ``description_fk(desc_calibrated, r)`` exactly.

    How the calibration is placed:

    - each patched link frame is ``M_cal_j(r) Z_j^-1 R_j^T``: the calibrated frame after
      joint j (``desc_calibrated``), turned back onto the URDF link frame by the part
      ``Z_j = Rz(phi) Tz(h)`` of its relation to the input frame that keeps the joint axis
      (taken from ``desc_nominal`` when given, else from ``desc_calibrated`` at zero
      readings), and ``R_j`` the rotation of z onto the joint's ``<axis>``. The axis stays
      as written; a tilted calibrated axis becomes a rotation in the joint origin.
    - URDF has no joint offset: a change of the reading offset (the identification model
      folds it into gamma_j) becomes ``Rz`` about the joint axis in that joint's origin.
      With ``desc_nominal`` (the uncalibrated model written back the same way, e.g.
      ``to_description(conv, conv.model, 'general')``) a gamma_j change is exactly a
      rotation ``R(axis_j, dgamma_j)`` appended to joint j's origin; without it the same
      rotation is expressed in joint j+1's origin (FK is exact either way).
    - a base transform of ``desc_calibrated`` goes into the first joint's origin; fixed
      joints before it are kept. Fixed joints after the last joint are kept, and the probe
      point moves instead (``patched_tool``).
    - an origin within 1e-11 mm / 1e-14 rad of the input's keeps its original text, so an
      uncalibrated model gives back the input unchanged.

    ``comment`` (optional) is written as an XML comment after the ``<robot>`` tag.

    ``calibration_tags``: the joint offset changes against ``desc_nominal`` are written as
    ``<calibration rising="..."/>`` (rad; added to an existing rising) instead of rotations
    in the origins, as ROS robot_calibration does; the joint position of the patched URDF is
    then the URDF joint position ``s r + c`` plus ``rising`` (a driver that ignores the tag
    misses the offsets). The origins carry the rest of the calibration.
    """
    revolute, origins, _, offsets = _patch_plan(source_urdf_path, desc_in, desc_calibrated,
                                                desc_nominal, calibration_tags)
    changed = {}
    for j in revolute:
        old = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
        old[:3, 3] *= 1000.0
        new = origins[j.name]
        if np.abs(new[:3, 3] - old[:3, 3]).max() > _KEEP_MM \
                or np.abs(new[:3, :3] - old[:3, :3]).max() > _KEEP_RAD:
            changed[j.name] = new
    data = read_input_bytes(source_urdf_path, "a URDF file")
    rising = {nm: v for nm, v in offsets.items() if abs(v) > _KEEP_RAD} \
        if calibration_tags else {}
    return _rewrite(data, str(source_urdf_path), changed, comment, rising)


def _tag_end(data: bytes, start: int) -> int:
    """Index just after the '>' closing the tag that starts at ``data[start] == '<'``."""
    quote = None
    for i in range(start + 1, len(data)):
        c = data[i:i + 1]
        if quote:
            if c == quote:
                quote = None
        elif c in (b'"', b"'"):
            quote = c
        elif c == b">":
            return i + 1
    raise InputError("unterminated XML tag")


def _origin_tag(t: FloatArray, empty: bool) -> bytes:
    xyz, rpy = xyz_rpy_from_transform(t)

    def num(v: float) -> str:  # 1e-15 m / rad: far below 1e-9 mm at arm scale
        r = round(float(v), 15)
        return repr(0.0 if r == 0 else r)

    tag = (f'<origin xyz="{" ".join(num(v / 1000.0) for v in xyz)}" '
           f'rpy="{" ".join(num(v) for v in rpy)}"' + ("/>" if empty else ">"))
    return tag.encode("utf-8")


def _rewrite(data: bytes, src: str, origins: dict[str, FloatArray],
             comment: str | None, rising: dict[str, float] | None = None) -> str:
    """Replace (or insert) the ``<origin>`` of the top-level joints named in ``origins``,
    and add ``rising`` (rad) to their ``<calibration>`` tags (inserted if missing)."""
    rising = rising or {}
    parser = expat.ParserCreate()
    stack: list[str] = []
    joint: list[str | None] = [None]
    found: dict[str, list[int | None]] = {}  # name -> [joint tag start, origin tag start]
    calib: dict[str, tuple[int, dict]] = {}  # name -> (calibration tag start, attributes)
    joint_at: dict[str, int] = {}
    robot_tag: list[int] = []

    def start(tag, attrs):
        here = parser.CurrentByteIndex
        if tag == "robot" and not stack:
            robot_tag.append(here)
        if tag == "joint" and stack == ["robot"]:
            joint[0] = attrs.get("name")
            if joint[0] is not None:
                joint_at[joint[0]] = here
            if joint[0] in origins:
                found[joint[0]] = [here, None]
        elif tag == "calibration" and stack == ["robot", "joint"] and joint[0] in rising:
            calib[joint[0]] = (here, dict(attrs))
        elif tag == "origin" and stack == ["robot", "joint"] and joint[0] in found \
                and found[joint[0]][1] is None:
            found[joint[0]][1] = here
        stack.append(tag)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as err:
        raise InputError(f"{src}: cannot parse the URDF XML: {err}") from err
    missing = (set(origins) - set(found)) | (set(rising) - set(joint_at))
    if missing:
        raise InputError(f"{src}: joint(s) {sorted(missing)} not found as <joint> elements")
    edits: list[tuple[int, int, bytes]] = []
    for name, (j_start, o_start) in found.items():
        assert j_start is not None  # set with the entry
        if o_start is None:  # no <origin>: insert one after the joint's start tag
            at = _tag_end(data, j_start)
            edits.append((at, at, b"\n    " + _origin_tag(origins[name], True)))
        else:
            stop = _tag_end(data, o_start)
            empty = data[stop - 2:stop] == b"/>"
            edits.append((o_start, stop, _origin_tag(origins[name], empty)))
    for name, dc in rising.items():
        if name in calib:
            c_start, attrs = calib[name]
            try:
                old = float(attrs.get("rising", 0.0))
            except ValueError:
                raise InputError(f"{src}: joint '{name}': <calibration rising=...> is not a "
                                 "number") from None
            rest = "".join(f' {k}="{_xml(v)}"' for k, v in attrs.items() if k != "rising")
            stop = _tag_end(data, c_start)
            close = "/>" if data[stop - 2:stop] == b"/>" else ">"
            tag = f'<calibration rising="{old + dc!r}"{rest}{close}'.encode()
            edits.append((c_start, stop, tag))
        else:
            at = _tag_end(data, joint_at[name])
            edits.append((at, at, f'\n    <calibration rising="{dc!r}"/>'.encode()))
    if comment and robot_tag:
        at = _tag_end(data, robot_tag[0])
        text = xml_comment(comment)
        edits.append((at, at, f"\n  <!-- {text} -->".encode()))
    for a, b, new in sorted(edits, reverse=True):
        data = data[:a] + new + data[b:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{src}: the URDF is not UTF-8 text: {err}") from err
