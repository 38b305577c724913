"""A corpus of malformed / hostile mesh uploads (issue 10): each entry is ``(name, filename, bytes, form)``.

Kinds: empty and truncated files, lying headers and huge declared counts, garbage in every accepted format,
non-finite and degenerate geometry, open / multi-body / absurdly scaled meshes, ZIP and gzip containers (a zip bomb
named ``.dae``), glTF instancing bombs and external references, XML external entities and billion laughs, bad form
fields. Every one must give a 4xx problem+json and store nothing.
"""

from __future__ import annotations

import gzip
import io
import json
import struct
import zipfile

import numpy as np
import trimesh

FORM = {"units": "m", "mass_kg": "0.1"}


def _stl(mesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def _box(scale=1.0):
    m = trimesh.creation.box(extents=(0.05, 0.09, 0.14))
    m.apply_scale(scale)
    return m


def _zip_bomb() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("model.dae", b"<" + b"A" * (200 * 1024 * 1024) + b">")  # 200 MB of one tag, ~200 KB zipped
    return buf.getvalue()


def _gltf_instancing_bomb(glb: bool) -> bytes:
    """One 12-triangle box instanced 10^6 times through a 6-deep tree of 10 children per node."""
    box = _box()
    pos = np.asarray(box.vertices, dtype="<f4").tobytes()
    idx = np.asarray(box.faces, dtype="<u4").tobytes()
    blob = pos + idx
    nodes = []
    levels = 6
    # node k at level l has children at level l+1; all share 10 children, so the graph is small but paths are many
    for lvl in range(levels):
        nodes.append({"children": [lvl + 1] * 10} if lvl < levels - 1 else {"mesh": 0})
    nodes[-1] = {"mesh": 0}
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
            {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": len(box.vertices),
                "type": "VEC3",
                "min": [-0.1] * 3,
                "max": [0.1] * 3,
            },
            {"bufferView": 1, "componentType": 5125, "count": box.faces.size, "type": "SCALAR"},
        ],
    }
    if not glb:
        import base64

        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        return json.dumps(doc).encode()
    return _glb(doc, blob)


def _glb(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def _gltf_huge_count() -> bytes:
    doc = json.loads(_gltf_instancing_bomb(False))
    doc["nodes"] = [{"mesh": 0}]
    doc["scenes"] = [{"nodes": [0]}]
    doc["accessors"][1]["count"] = 3_000_000_000
    return json.dumps(doc).encode()


def _gltf_external_uri() -> bytes:
    doc = json.loads(_gltf_instancing_bomb(False))
    doc["nodes"] = [{"mesh": 0}]
    doc["scenes"] = [{"nodes": [0]}]
    doc["buffers"][0]["uri"] = "file:///etc/passwd"
    return json.dumps(doc).encode()


_DAE_HEAD = b'<?xml version="1.0"?>\n'
_DAE_BODY = (
    b'<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">'
    b'<asset><unit meter="1"/></asset>%s</COLLADA>'
)


def _xxe() -> bytes:
    return _DAE_HEAD + b'<!DOCTYPE c [<!ENTITY x SYSTEM "file:///etc/passwd">]>' + _DAE_BODY % b"<asset>&x;</asset>"


def _billion_laughs() -> bytes:
    ents = b'<!ENTITY l0 "lol">' + b"".join(b'<!ENTITY l%d "%s">' % (i, b"&l%d;" % (i - 1) * 10) for i in range(1, 10))
    return _DAE_HEAD + b"<!DOCTYPE c [" + ents + b"]>" + _DAE_BODY % b"<asset>&l9;</asset>"


def _dae_huge_count() -> bytes:
    geo = (
        b'<library_geometries><geometry id="g"><mesh><source id="s"><float_array id="a" count="9">'
        b'0 0 0 1 0 0 0 1 0</float_array></source><vertices id="v"><input semantic="POSITION" source="#s"/>'
        b'</vertices><triangles count="900000000"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p>'
        b"</triangles></mesh></geometry></library_geometries>"
    )
    return _DAE_HEAD + _DAE_BODY % geo


def _binary_stl_header(n: int, actual: int) -> bytes:
    tri = struct.pack("<12fH", *([0.0] * 12), 0)
    return b"\0" * 80 + struct.pack("<I", n) + tri * actual


def corpus() -> list[tuple[str, str, bytes, dict]]:
    box_stl = _stl(_box())
    rng = np.random.default_rng(7)
    two = trimesh.util.concatenate([_box(), _box().apply_translation([0.5, 0, 0])])
    tri = trimesh.Trimesh(vertices=[[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]], faces=[[0, 1, 2]], process=False)
    nan_stl = box_stl[: 84 + 12] + struct.pack("<f", float("nan")) + box_stl[84 + 16 :]
    inf_obj = b"v 0 0 0\nv 1 0 0\nv inf 1 0\nf 1 2 3\n"
    degenerate = b"".join(b"v 0.01 0.01 0.01\n" for _ in range(4)) + b"f 1 2 3\nf 1 3 4\nf 1 2 4\nf 2 3 4\n"
    huge_obj = b"v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n" + b"f 1 2 3\n" * 600_000
    items: list[tuple[str, str, bytes, dict]] = [
        ("empty STL", "e.stl", b"", FORM),
        ("empty OBJ", "e.obj", b"", FORM),
        ("truncated binary STL", "t.stl", box_stl[: len(box_stl) // 2], FORM),
        ("binary STL header claims 10M triangles", "h.stl", _binary_stl_header(10_000_000, 2), FORM),
        ("binary STL header claims 3 of 12", "m.stl", _binary_stl_header(3, 12), FORM),
        ("binary STL, zero triangles", "z.stl", _binary_stl_header(0, 0), FORM),
        ("ASCII STL garbage", "g.stl", b"solid x\nfacet normal what\nendsolid\n", FORM),
        ("STL with a NaN vertex", "nan.stl", nan_stl, FORM),
        ("OBJ point cloud (no faces)", "p.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", FORM),
        ("OBJ faces reference missing vertices", "r.obj", b"v 0 0 0\nv 1 0 0\nf 1 2 99\n", FORM),
        ("OBJ with mtllib /etc/passwd and no geometry", "m.obj", b"mtllib /etc/passwd\nusemtl x\n", FORM),
        ("OBJ with an infinite vertex", "inf.obj", inf_obj, FORM),
        ("OBJ degenerate (all vertices equal)", "d.obj", degenerate, FORM),
        ("OBJ with 600k faces", "big.obj", huge_obj, FORM),
        ("OBJ negative indices, no vertices", "n.obj", b"f -1 -2 -3\n", FORM),
        ("HTML named .obj", "x.obj", b"<html><script>alert(1)</script></html>", FORM),
        (
            "PLY declares 10^9 faces",
            "h.ply",
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement face 1000000000\n"
            b"property list uchar int vertex_indices\nend_header\n0 0 0\n",
            FORM,
        ),
        ("PLY garbage", "g.ply", b"ply\nformat binary_little_endian 1.0\n" + rng.bytes(4000), FORM),
        ("random bytes .ply", "r.ply", rng.bytes(10_000), FORM),
        ("OFF declares 10^9 faces", "h.off", b"OFF\n3 1000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", FORM),
        ("OFF truncated", "t.off", b"OFF\n8 12 0\n0 0 0\n", FORM),
        ("random bytes .off", "r.off", rng.bytes(10_000), FORM),
        ("GLB bad magic", "b.glb", b"NOPE" + rng.bytes(1000), FORM),
        (
            "GLB JSON chunk past the end",
            "c.glb",
            b"glTF" + struct.pack("<II", 2, 100) + struct.pack("<I4s", 10**6, b"JSON") + b"{}",
            FORM,
        ),
        ("random bytes .glb", "r.glb", rng.bytes(10_000), FORM),
        ("glTF instancing bomb (10^5 x 12 triangles)", "bomb.gltf", _gltf_instancing_bomb(False), FORM),
        ("GLB instancing bomb", "bomb.glb", _gltf_instancing_bomb(True), FORM),
        ("glTF accessor count 3e9", "count.gltf", _gltf_huge_count(), FORM),
        ("glTF buffer file:///etc/passwd", "ext.gltf", _gltf_external_uri(), FORM),
        ("glTF invalid JSON", "bad.gltf", b'{"asset": ', FORM),
        ("zip bomb named .dae", "bomb.dae", _zip_bomb(), FORM),
        ("zip named .stl", "z.stl", _zip_bomb()[:2000], FORM),
        ("gzip named .obj", "g.obj", gzip.compress(b"v 0 0 0\n" * 1000), FORM),
        ("DAE XXE (file:///etc/passwd)", "xxe.dae", _xxe(), FORM),
        ("DAE billion laughs", "lol.dae", _billion_laughs(), FORM),
        ("DAE garbage XML", "g.dae", b"<COLLADA><unclosed", FORM),
        ("DAE declares 9e8 triangles", "h.dae", _dae_huge_count(), FORM),
        ("JSON named .stl", "j.stl", b'{"not": "a mesh"}', FORM),
        ("open mesh (one triangle)", "tri.stl", _stl(tri), FORM),
        ("two separate bodies", "two.stl", _stl(two), FORM),
        ("box scaled x1e-9", "tiny.stl", _stl(_box(1e-9)), FORM),
        ("box scaled x1e12", "huge.stl", _stl(_box(1e12)), FORM),
        ("unknown extension", "x.exe", box_stl, FORM),
        ("no extension, no format", "noext", box_stl, FORM),
        ("bad units", "u.stl", box_stl, {"units": "furlong", "mass_kg": "0.1"}),
        ("negative mass", "m.stl", box_stl, {"units": "m", "mass_kg": "-1"}),
        ("NaN mass", "m.stl", box_stl, {"units": "m", "mass_kg": "nan"}),
        ("friction 1e9", "f.stl", box_stl, {"units": "m", "mass_kg": "0.1", "mu_hand": "1e9"}),
    ]
    return items
