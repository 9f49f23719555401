"""Write a calibrated robot back as the user's own robot file (DH YAML or URDF)."""

from __future__ import annotations

from planecal import __version__
from planecal.core.model import Model
from planecal.data.io import write_text
from planecal.robot.convert import Conversion
from planecal.robot.describe import description_to_yaml
from planecal.robot.export import to_description
from planecal.robot.urdf import description_to_urdf, patch_urdf, patched_tool


def export_robot(path: str, conversion: Conversion, model: Model) -> None:
    """Write ``model`` (the identification model of ``conversion``) to ``path``.

    ``.urdf``: for a robot read from a URDF, that URDF with only the chain's joint origins
    corrected (the corrected tool point as a comment); else a URDF of the DH chain. Any other
    name: a DH table in the description's own convention (standard or modified DH), in its
    base frame, Hayati rows with a ``beta`` column (Rz Tz Tx Rx Ry). Lengths mm, angles deg.
    """
    conv = conversion
    if path.endswith(".urdf"):
        desc = to_description(conv, model, "general")
        src_desc = conv.description
        if src_desc.convention == "urdf" and src_desc.meta.get("urdf"):
            # URDF input: patch the user's own file (only the chain's joint origins change)
            nominal = to_description(conv, conv.model, "general")
            tool = patched_tool(src_desc.meta["urdf"], src_desc, desc, desc_nominal=nominal)
            note = (f"calibrated by planecal {__version__}: joint origins of "
                    f"{src_desc.meta['base_link']} -> {src_desc.meta['tip_link']} corrected; "
                    f"probe tool point in {src_desc.meta['tip_link']}: "
                    f"[{', '.join(f'{v:.6f}' for v in tool)}] mm (set tool: to this)")
            write_text(path, patch_urdf(src_desc.meta["urdf"], src_desc, desc,
                                        desc_nominal=nominal, comment=note))
            return
        write_text(path, description_to_urdf(desc))
        return
    convention = conv.description.convention
    if convention not in ("standard_dh", "modified_dh"):
        convention = "standard_dh"
    desc = to_description(conv, model, convention, hayati="beta")
    write_text(path, description_to_yaml(
        desc, header=f"calibrated by planecal {__version__}: {convention} in the base frame "
        "(Hayati rows written with a beta column: Rz Tz Tx Rx Ry)"))
