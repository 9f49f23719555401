"""Names that travel into files: robot, joint, plane and pose names, checked and quoted.

A name a user gives (a robot's ``name:``, a DH row's ``name:``, a URDF's joint names, a plane
label) ends up in YAML exports, CSV comment lines, URDF attributes and comments, URScript,
HTML and JSON. Two rules keep every one of those files readable back:

- **checked when read** (``check_name``): a name is text of at most ``MAX_NAME_CHARS``
  characters with no line break or other control character (Unicode categories Cc, Cf, Cs,
  Co, Cn, Zl, Zp): such a character would end a CSV comment or a YAML scalar. Joint names of
  a DH table also exclude ``JOINT_NAME_FORBIDDEN`` (``,`` separates ``--fix`` entries, ``.``
  joint from column in ``J1.d``, ``=`` a name from its value);
- **quoted when written** (``yaml_quoted``, ``one_line``, ``xml_comment``), so that a name
  built in Python, which skipped the check, cannot break a file either.

HTML and XML attributes are escaped where they are written (``html.escape``, ``urdf._xml``);
URScript names pass ``output.program._label``; JSON quotes itself.
"""

from __future__ import annotations

import unicodedata

import yaml

from planecal.core.limits import short_repr
from planecal.errors import InputError

MAX_NAME_CHARS = 200
"""Longest robot, joint or plane name (characters)."""
JOINT_NAME_FORBIDDEN = ",.="
"""Characters a DH joint name cannot hold: ``--fix J1.d=3,J2.a`` would not parse."""
_BAD_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"})


def _bad_char(text: str) -> str | None:
    return next((c for c in text if unicodedata.category(c) in _BAD_CATEGORIES), None)


def check_name(value: object, what: str, where: str, *, forbid: str = "") -> str:
    """``value`` as a name (stripped), or an ``InputError`` naming ``where`` and ``what``.

    ``what`` says which name ('robot name', 'joint name', 'plane label'); ``forbid`` lists
    further characters the name cannot hold (e.g. ``JOINT_NAME_FORBIDDEN``).
    """
    if isinstance(value, bool) or not isinstance(value, str | int):
        raise InputError(f"{where}: the {what} must be text, got {short_repr(value)}")
    text = str(value).strip()
    if not text:
        raise InputError(f"{where}: the {what} is empty; give a name")
    if len(text) > MAX_NAME_CHARS:
        raise InputError(f"{where}: the {what} {short_repr(text)} has {len(text)} characters; "
                         f"at most {MAX_NAME_CHARS}")
    bad = _bad_char(text)
    if bad is not None:
        raise InputError(f"{where}: the {what} {short_repr(text)} holds a line break or "
                         f"control character (U+{ord(bad):04X}); names are written into "
                         "YAML, CSV comments, URDF and scripts: use printable characters")
    hit = next((c for c in text if c in forbid), None)
    if hit is not None:
        raise InputError(f"{where}: the {what} {short_repr(text)} holds '{hit}'; a {what} "
                         f"cannot hold any of {' '.join(forbid)} (they separate --fix "
                         "entries such as J1.d=330,J2.a)")
    return text


def one_line(text: object) -> str:
    """``text`` on one line: every line break or control character as its escape (``\\n``),
    for a comment line of a CSV, YAML or script file."""
    s = str(text)
    if _bad_char(s) is None:
        return s
    return "".join(c.encode("unicode_escape").decode("ascii")
                   if unicodedata.category(c) in _BAD_CATEGORIES else c for c in s)


def yaml_quoted(text: object) -> str:
    """``text`` as a double-quoted YAML scalar on one line, valid in block and flow context
    (a comma, colon, brace or line break in it stays inside the string)."""
    return yaml.safe_dump(str(text), default_style='"', width=float("inf"),
                          allow_unicode=True).strip()


def xml_comment(text: object) -> str:
    """``text`` fit for an XML comment (``<!-- ... -->``): one line, no ``--``, no final
    ``-``."""
    s = one_line(text)
    while "--" in s:
        s = s.replace("--", "- -")
    return s + " " if s.endswith("-") else s
