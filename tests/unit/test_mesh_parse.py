"""service.api.mesh_parse: the bounded child really bounds (timeout, memory), and the pre-checks fire first."""

from __future__ import annotations

import io
import os

import pytest
import trimesh

from service.api import mesh_parse
from service.api.mesh_parse import MeshTooComplex, parse_bounded, precheck
from sim.errors import InvalidMesh
from sim.objects import load_mesh, mesh_sha256


def _stl(mesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def test_bounded_parse_gives_the_same_mesh_as_in_process(box_mesh):
    data = _stl(box_mesh)
    a = parse_bounded(data, file_type="stl", units="m")
    b = load_mesh(data, file_type="stl", units="m")
    assert mesh_sha256(a) == mesh_sha256(b) and a.is_volume


def test_wall_clock_limit_kills_the_child(box_mesh):
    with pytest.raises(InvalidMesh) as e:
        parse_bounded(
            _stl(trimesh.creation.icosphere(subdivisions=6, radius=0.05)), file_type="stl", units="m", timeout_s=0.01
        )
    assert e.value.defect == "parse-timeout"


def test_memory_limit_is_a_413_defect(monkeypatch):
    """With the pre-checks switched off, a zip bomb named .dae reaches pycollada in the child; the address-space
    limit stops it there (MemoryError → 413) and the caller is unharmed."""
    from tests.integration.malformed_corpus import _zip_bomb

    monkeypatch.setattr(mesh_parse, "precheck", lambda *a, **k: None)
    before = _rss()
    with pytest.raises(InvalidMesh) as e:
        parse_bounded(_zip_bomb(), file_type="dae", units="m", memory_bytes=64 << 20, timeout_s=60)
    assert isinstance(e.value, MeshTooComplex) or e.value.defect in ("unreadable", "parse-memory-limit")
    assert _rss() - before < 50 << 20


def test_prechecks():
    with pytest.raises(InvalidMesh, match="ZIP"):
        precheck(b"PK\x03\x04rest", "dae")
    with pytest.raises(InvalidMesh) as e:
        precheck(b'<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "b">]><x/>', "dae")
    assert e.value.defect == "xml-entities"
    with pytest.raises(InvalidMesh) as e:
        precheck(b"OFF\n3 600000 0\n", "off", max_faces=500_000)
    assert e.value.defect == "too-many-faces"


def _rss() -> int:
    with open(f"/proc/{os.getpid()}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0
