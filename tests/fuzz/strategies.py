"""Hypothesis strategies for every planecal input format and for option values.

Each strategy mutates a valid base text (so that many examples get past the first checks
and reach the numeric code) with hostile tokens: NaN, inf, huge and tiny numbers, wrong
types, control characters, markup, YAML aliases, XML entities, truncation.
"""

from __future__ import annotations

import json
import re

from hypothesis import strategies as st

NUMBERS = ["nan", "NaN", "inf", "-inf", "1e999", "-1e999", "1e308", "1e300", "-1e300",
           "1e-320", "0", "-0", "1e20", "123456789012345678901234567890", "9" * 400, "0x10",
           "1_0", "+5", "--1", "720", "-720", "3.14159", "1e7", "100000000"]
JUNK = ["", " ", "abc", "\x00", "\ufeff", "\r", '"1"', "\t1", "#", "\u0661\u0662", "q\u00b2",
        "<script>alert(1)</script>", "&amp;", "${x}", "%s", "..", "/dev/zero", "\\", "'"]
TOKENS = NUMBERS + JUNK


@st.composite
def mutated_lines(draw, base: str, tokens=TOKENS, max_ops: int = 6) -> str:
    """A text with whole-line and in-line mutations (CSV, YAML, XML alike)."""
    rows = base.splitlines()
    for _ in range(draw(st.integers(0, max_ops))):
        op = draw(st.sampled_from(["cell", "drop", "dup", "insert", "chars", "truncate",
                                   "number"]))
        if not rows:
            rows.append(draw(st.sampled_from(tokens)))
            continue
        i = draw(st.integers(0, len(rows) - 1))
        if op == "cell":
            cells = rows[i].split(",")
            j = draw(st.integers(0, len(cells) - 1))
            cells[j] = draw(st.sampled_from(tokens) | st.text(max_size=8))
            rows[i] = ",".join(cells)
        elif op == "drop":
            del rows[i]
        elif op == "dup":
            rows.insert(i, rows[i])
        elif op == "insert":
            rows.insert(i, draw(st.sampled_from(tokens) | st.text(max_size=30)))
        elif op == "chars":
            k = draw(st.integers(0, max(len(rows[i]) - 1, 0)))
            rows[i] = rows[i][:k] + draw(st.text(max_size=3)) + rows[i][k + 1:]
        elif op == "number":  # replace one number in the line by a hostile token
            import re

            nums = list(re.finditer(r"-?\d+(\.\d+)?(e-?\d+)?", rows[i]))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                rows[i] = rows[i][:m.start()] + draw(st.sampled_from(NUMBERS)) + rows[i][m.end():]
        else:
            del rows[draw(st.integers(1, len(rows))):]
    return "\n".join(rows) + draw(st.sampled_from(["\n", "", "\r\n"]))


YAML_EXTRAS = [
    "links: &a [{d: 1}, *a]",
    "x: &a [1]\ny: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\nz: &c [*b, *b, *b, *b, *b, *b, *b]",
    "links: !!python/object/apply:os.system ['true']",
    "1: 2", "? [1, 2]\n: 3", "name: [1, 2]", "fixed: a2", "joint_limits: [[0, 0]]",
    "d: 1" + "0" * 400, "links: []", "links: {a: 1}", "frame: base", "joints: 5",
    "- 1\n- 2", "name: &n x\nlinks: *n", "a: 2001-13-45",
]


@st.composite
def yaml_texts(draw, base: str) -> str:
    text = draw(mutated_lines(base))
    if draw(st.booleans()):
        extra = draw(st.sampled_from(YAML_EXTRAS))
        text = extra + "\n" + text if draw(st.booleans()) else text + "\n" + extra + "\n"
    return text


URDF_EXTRAS = [
    '<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;">]>',
    '<!DOCTYPE robot [<!ENTITY x SYSTEM "file:///etc/passwd">]>',
    '<joint name="j1" type="revolute"><parent link="l1"/><child link="l1"/></joint>',
    '<joint name="loop" type="fixed"><parent link="tool0"/><child link="base_link"/></joint>',
    '<link/>', '<joint type="fixed"/>', '<axis xyz="nan 0 0"/>', '<origin xyz="1 2"/>',
    '<limit lower="1" upper="-1"/>', '<color rgba="1 0"/>', '</robot>', '<robot>',
    '<joint name="p" type="prismatic"><parent link="l1"/><child link="zz"/></joint>',
]
URDF_NUMBERS = ["nan", "inf", "1e400", "1 2", "1 2 3 4", "", "a b c", "0 0 0", "1e300 0 0"]


@st.composite
def urdf_texts(draw, base: str) -> str:
    text = draw(mutated_lines(base, tokens=TOKENS + URDF_EXTRAS, max_ops=4))
    if draw(st.booleans()):  # replace one attribute value
        import re

        attrs = list(re.finditer(r'(xyz|rpy|lower|upper|link|name|type)="([^"]*)"', text))
        if attrs:
            m = attrs[draw(st.integers(0, len(attrs) - 1))]
            val = draw(st.sampled_from(URDF_NUMBERS + ["l1", "tool0", "base_link", "x", "fixed",
                                                       "revolute", "planar"]))
            text = text[:m.start(2)] + val + text[m.end(2):]
    if draw(st.booleans()):
        extra = draw(st.sampled_from(URDF_EXTRAS))
        lines = text.split("\n")
        at = draw(st.integers(0, len(lines)))
        lines.insert(at, extra)
        text = "\n".join(lines)
    return text


HOSTILE_VALUES = st.one_of(
    st.sampled_from([None, True, -1, 0, 10**400, 1e308, float("nan"), float("inf"), "",
                     "<script>alert(\"x\")</script>", "&<>\"'", [], {}, [None], {"a": [1]},
                     "a" * 5000, -1e300])
    | st.text(max_size=20) | st.integers() | st.floats()
    | st.lists(st.floats(), max_size=4) | st.dictionaries(st.text(max_size=4), st.floats(),
                                                          max_size=3))


@st.composite
def result_docs(draw, base: dict) -> str:
    """A RESULT.json text: some fields replaced by hostile values (types, markup, sizes)."""
    doc = json.loads(json.dumps(base))
    keys = sorted(doc)
    for _ in range(draw(st.integers(1, 4))):
        k = draw(st.sampled_from(keys))
        v = draw(HOSTILE_VALUES)
        if isinstance(doc.get(k), dict) and doc[k] and draw(st.booleans()):
            sub = draw(st.sampled_from(sorted(doc[k])))
            doc[k][sub] = v
        else:
            doc[k] = v
    text = json.dumps(doc, allow_nan=True, default=str)
    if draw(st.integers(0, 9)) == 0:
        text = text[: draw(st.integers(0, len(text)))]
    return text


INT_VALUES = ["-1", "0", "1", "2", "3", "7", "-9223372036854775809", "9223372036854775808",
              "100000000", "1000000", "1e3", "abc", "", "9" * 50, "+3", " 4"]
FLOAT_VALUES = ["0", "0.1", "0.25", "-1", "nan", "inf", "-inf", "1e308", "1e-320", "abc",
                "1,2", "0.1,0.1,0.1,0.1,0.1,0.1", "0.1,nan", "1e999", "100", "101"]
GRID_VALUES = ["2x2", "0x0", "1x0", "1000000x1", "1x1000000", "2x", "x", "2x2x2", "-1x3",
               "3X3", "99999999999999999999x1", "1.5x2", ""]


# --- YAML aliases under accepted keys (issue 26: a "billion laughs" under tool: hung) ------
ALIAS_KEYS = ("tool", "d", "a", "alpha", "theta_offset", "joint_signs", "ball_radius", "base",
              "xyz", "rpy", "joint_limits", "name", "convention", "gamma", "beta", "label", "z",
              "x", "point", "normal", "region", "center", "links", "joints", "fixed", "urdf",
              "base_link", "tip_link", "frame")
_VALUE = re.compile(r"(?P<key>\b(?:" + "|".join(ALIAS_KEYS) + r"))\s*:\s*(?P<value>\[[^\[\]\n]*\]"
                    r"|\{[^{}\n]*\}|[^,{}\[\]\n#]+)")


def laughs(depth: int, width: int = 9, leaf: str = "1") -> str:
    """A flow-style YAML value whose aliases expand to width**depth leaves (anchors L0..)."""
    text = f"&L0 [{', '.join([leaf] * width)}]"
    for k in range(1, depth):
        text = f"&L{k} [{text}" + f", *L{k - 1}" * (width - 1) + "]"
    return text


@st.composite
def aliased_yaml(draw, base: str) -> str:
    """``base`` with the value of one accepted key replaced by an alias construct: a
    "billion laughs" of some depth, a recursive alias, an alias to another value of the
    file (valid YAML that must read as if written out), or an undefined alias."""
    spots = list(_VALUE.finditer(base))
    if not spots:
        return base
    m = spots[draw(st.integers(0, len(spots) - 1))]
    old = m.group("value").strip()
    kind = draw(st.sampled_from(["laughs", "laughs", "recursive", "same", "undefined",
                                 "anchor-use"]))
    if kind == "laughs":
        new = laughs(draw(st.integers(1, 10)), draw(st.sampled_from([2, 3, 9])),
                     draw(st.sampled_from(["1", "0", "{d: 1}", "[1, 2, 3]", "x", old])))
    elif kind == "recursive":
        new = draw(st.sampled_from(["&R [1, *R]", "&R {d: *R}", "&R [*R, *R, *R]"]))
    elif kind == "same":  # anchor the old value and refer to it: the same document
        new = f"&S {old}"
    elif kind == "undefined":
        new = "*nowhere"
    else:  # another spot refers to this one's anchor
        others = [o for o in spots if o.start() > m.end()]
        if not others:
            return base[:m.start("value")] + f"&S {old}" + base[m.end("value"):]
        o = others[draw(st.integers(0, len(others) - 1))]
        return (base[:m.start("value")] + f"&S {old}" + base[m.end("value"):o.start("value")]
                + "*S" + base[o.end("value"):])
    return base[:m.start("value")] + new + base[m.end("value"):]


# --- accuracy points (issue 26: 2 points gave a traceback, 212 identical ones RMS 0) -------
@st.composite
def point_csvs(draw, base: str) -> str:
    """A points CSV (q1..qn,x,y,z): mutated lines, or a degenerate set (few rows, one row
    repeated, all points equal or on one line)."""
    kind = draw(st.sampled_from(["mutated", "mutated", "few", "repeat", "same", "line"]))
    if kind == "mutated":
        return draw(mutated_lines(base))
    lines = base.splitlines()
    head = [ln for ln in lines if ln.startswith("#") or ln.startswith("q")]
    rows = [ln for ln in lines if ln and not ln.startswith("#") and not ln.startswith("q")]
    if kind == "few":
        rows = rows[:draw(st.integers(0, 5))]
    elif kind == "repeat":
        rows = [rows[0]] * draw(st.integers(1, 300)) + rows[:draw(st.integers(0, 4))]
    else:
        out = []
        for i, r in enumerate(rows):
            cells = r.split(",")
            x = 10.0 * i if kind == "line" else 0.0
            cells[-3:] = [f"{x:g}", f"{2 * x:g}", f"{-x:g}"]
            out.append(",".join(cells))
        rows = out
    return "\n".join(head + rows) + "\n"
