"""The DXF cut sheets read by an independent reader, ezdxf, against the SVG ones beside them.

For every cut_*.dxf of a results folder: AutoCAD 2000 or later, $INSUNITS = 4 (mm), the layers
CUT and ENGRAVE, every LWPOLYLINE on CUT and closed, every CIRCLE on CUT, every TEXT on ENGRAVE;
and beam by beam, in the SVG's order, the same number of outlines and holes with the same
coordinates to 1e-6 mm (the SVG's y turned up about the lower edge of its canvas, as
src/export/cut_dxf.rs documents). Usage: python3 check_dxf.py RESULTS_DIR
"""

import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import ezdxf

SVG = "{http://www.w3.org/2000/svg}"
TOL = 1e-6


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def svg_beams(path):
    """Per beam group of the cut layer, in order: its outlines (point lists) and holes."""
    root = ET.parse(path).getroot()
    x0, y0, w, h = (float(v) for v in root.get("viewBox").split())
    top = y0 + h
    cut = next(g for g in root.iter(f"{SVG}g") if g.get("id") == "cut")
    beams = []
    for group in cut.findall(f"{SVG}g"):
        outlines = []
        for p in group.findall(f"{SVG}path"):
            pts = re.findall(r"[ML]\s*(-?[\d.]+),(-?[\d.]+)", p.get("d"))
            outlines.append([(float(x), top - float(y)) for x, y in pts])
        holes = [
            (float(c.get("cx")), top - float(c.get("cy")), float(c.get("r")))
            for c in group.findall(f"{SVG}circle")
        ]
        beams.append((group.get("id"), outlines, holes))
    return beams


def check(dxf_path):
    doc = ezdxf.readfile(dxf_path)
    if doc.dxfversion < "AC1015":
        fail(f"{dxf_path}: DXF version {doc.dxfversion}, expected AutoCAD 2000 (AC1015) or later")
    if doc.header.get("$INSUNITS") != 4:
        fail(f"{dxf_path}: $INSUNITS = {doc.header.get('$INSUNITS')}, expected 4 (mm)")
    layers = {layer.dxf.name for layer in doc.layers}
    if not {"CUT", "ENGRAVE"} <= layers:
        fail(f"{dxf_path}: layers {sorted(layers)}, expected CUT and ENGRAVE")
    cut = []
    texts = 0
    for e in doc.modelspace():
        kind, layer = e.dxftype(), e.dxf.layer
        if kind in ("LWPOLYLINE", "CIRCLE"):
            if layer != "CUT":
                fail(f"{dxf_path}: a {kind} on layer {layer}, expected CUT")
            if kind == "LWPOLYLINE" and not e.closed:
                fail(f"{dxf_path}: an open outline")
            cut.append(e)
        elif kind == "TEXT":
            if layer != "ENGRAVE":
                fail(f"{dxf_path}: a label on layer {layer}, expected ENGRAVE")
            texts += 1
        else:
            fail(f"{dxf_path}: unexpected entity {kind}")
    beams = svg_beams(dxf_path.with_suffix(".svg"))
    k = 0
    worst = 0.0
    for beam, outlines, holes in beams:
        for outline in outlines:
            e = cut[k] if k < len(cut) else None
            k += 1
            if e is None or e.dxftype() != "LWPOLYLINE":
                fail(f"{dxf_path}: {beam}: an outline expected")
            points = list(e.get_points("xy"))
            if len(points) != len(outline):
                fail(f"{dxf_path}: {beam}: {len(points)} outline points, the SVG has {len(outline)}")
            for (x, y), (sx, sy) in zip(points, outline):
                worst = max(worst, abs(x - sx), abs(y - sy))
        for sx, sy, sr in holes:
            e = cut[k] if k < len(cut) else None
            k += 1
            if e is None or e.dxftype() != "CIRCLE":
                fail(f"{dxf_path}: {beam}: {len(holes)} holes in the SVG, fewer circles here")
            c = e.dxf.center
            worst = max(worst, abs(c.x - sx), abs(c.y - sy), abs(e.dxf.radius - sr))
    if k != len(cut):
        fail(f"{dxf_path}: {len(cut) - k} cut entities more than the SVG has")
    if worst > TOL:
        fail(f"{dxf_path}: coordinates differ from the SVG's by up to {worst:.3g} mm")
    print(
        f"ok {dxf_path.name}: {len(beams)} beams, {len(cut)} cut entities, {texts} labels, "
        f"largest difference from the SVG {worst:.2g} mm"
    )


def main():
    folder = Path(sys.argv[1])
    files = sorted(folder.glob("cut_*.dxf"))
    if not files:
        fail(f"no cut_*.dxf in {folder}")
    for f in files:
        check(f)


if __name__ == "__main__":
    main()
