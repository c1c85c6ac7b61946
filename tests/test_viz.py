"""The visual record (jaxmanip.viz, ``jaxmanip show`` / ``jaxmanip figures``) on a small synthetic
plan: the .rrd is read back with rerun's own reader (entity paths, tree nodes and edges, rejected
candidates by reason, animation frames and time points, time series), the PNGs are decoded from
their IHDR chunk (size exact), and the CLI returns 0, or 2 with one line for a bad plan file.

The plan: 2 edges (RRR then RSR) of 6 samples, the hand near the design grasp q = (0, 118.19,
-84.31) deg per finger, contacts at the plate face centres; a tree of 4 nodes (path 0 -> 1 ->
goal) and 6 candidates, 3 of them rejected.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxmanip.cli import main
from jaxmanip.config import load_config
from jaxmanip.io.planfile import read_plan, write_plan
from jaxmanip.kernels.hand import forward_kinematics, load_hand, plate_frames
from jaxmanip.viz import (
    MAX_SNAPSHOTS,
    as_plan,
    parse_size,
    quat_xyzw,
    record_plan,
    rot_from_wxyz,
    shown_reason,
    snapshot_nodes,
    tree_view,
    write_figures,
)

E, T = 2, 6
K = E * T
MODES = [[0, 0, 0], [0, 1, 0]]
TREE_MODES = ["RRR", "RRS", "RSR", "SRR"]
REJECTED = [  # (reasons per mode, first_fail per mode) -> the reason shown (most advanced mode)
    (["joint limit", "force", "force", "force"], [30, 12, 1, 1], "joint limit"),
    (["off plate", "force", "force", "collision"], [11, 1, 1, 19], "collision"),
    (["joint limit", "force", "torque", "force"], [5, 1, 9, 1], "torque"),
]


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wxyz_z(a):
    return [float(np.cos(a / 2)), 0.0, 0.0, float(np.sin(a / 2))]


@jax.jit
def _plates(model, q):
    def one(qk):
        return plate_frames(model, *forward_kinematics(model, qk))

    return jax.vmap(one)(q)


def synthetic_arrays() -> dict:
    cfg = load_config()
    model = load_hand(cfg.hand.urdf)
    t = np.concatenate([e + np.linspace(0.0, 1.0, T) for e in range(E)])
    edge = np.repeat(np.arange(E), T)
    q0 = np.deg2rad(np.tile([0.0, 118.19, -84.31], 3))
    wiggle = 0.02 * np.sin(np.pi * t)[:, None] * np.tile([1.0, 0.5, -0.5], 3)
    q = q0 + wiggle
    qd = 0.02 * np.pi * np.cos(np.pi * t)[:, None] * np.tile([1.0, 0.5, -0.5], 3)
    tau = 0.5 * np.sin(t)[:, None] + 0.1 * np.arange(9)[None]
    x0 = np.asarray(cfg.task.init_position)
    object_pos = x0 + 0.01 * t[:, None] * np.array([1.0, 1.0, 1.0])
    object_rot = np.stack([_rot_z(0.1 * tk) for tk in t])
    Rb, face = _plates(model, q)
    normal = np.asarray(Rb)[:, :, :, 2]  # the plate's +z face normal points into the object
    force = 3.0 * normal + 0.5 * np.asarray(Rb)[:, :, :, 0]
    ends = [0, T, K - 1]
    arrays = {
        "t": t,
        "edge": edge,
        "object_pos": object_pos,
        "object_rot": object_rot,
        "q": q,
        "qd": qd,
        "tau": tau,
        "contact_point": np.asarray(face, dtype=np.float64),
        "contact_normal": np.asarray(normal, dtype=np.float64),
        "contact_force": np.asarray(force, dtype=np.float64),
        "mode": np.array(MODES, dtype=np.int64),
        "nodes_pos": object_pos[ends],
        "nodes_rot": object_rot[ends],
    }
    nodes_pos = [object_pos[0], object_pos[T], x0 + [0.01, -0.01, 0.0], x0 + [0.02, -0.01, 0.01]]
    nodes_quat = [_wxyz_z(0.0), _wxyz_z(0.1), _wxyz_z(-0.2), _wxyz_z(0.3)]
    cands = [
        {
            "pos": list(map(float, nodes_pos[k])),
            "quat": nodes_quat[k],
            "near": near,
            "reachable": True,
            "reasons": ["ok", "force", "ok", "force"],
            "first_fail": [T, 1, T, 2],
        }
        for k, near in ((1, 0), (2, 0), (3, 2))
    ]
    for i, (reasons, ff, _) in enumerate(REJECTED):
        cands.insert(
            2 * i,
            {
                "pos": list(map(float, x0 + [0.0, 0.01 * (i + 1), -0.01])),
                "quat": _wxyz_z(0.05),
                "near": i % 2,
                "reachable": False,
                "reasons": reasons,
                "first_fail": ff,
            },
        )
    urdf = Path(cfg.hand.urdf)
    meta = {
        "config": cfg.to_dict(),
        "model": {
            "urdf": str(urdf),
            "urdf_xml": urdf.read_text(),
            "object_radii": list(cfg.object.radii),
            "object_mass": cfg.object.mass,
            "friction": cfg.contact.friction,
            "gravity": list(cfg.world.gravity),
        },
        "seed": 0,
        "success": True,
        "time_s": 0.1,
        "candidates": len(cands),
        "subgoals": 3,
        "switches": 1,
        "edges": E,
        "mode_sequence": ["RRR", "RSR"],
        "solver": {"f_min": cfg.contact.f_min},
        "tree": {
            "nodes_pos": [list(map(float, v)) for v in nodes_pos],
            "nodes_quat": nodes_quat,
            "parent": [-1, 0, 0, 2],
            "node_mode": [None, "RRR", "RRS", "RRR"],
            "path_nodes": [0, 1],
            "modes": TREE_MODES,
            "candidates": cands,
        },
        "version": "0.1.0",
        "format": 1,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    return arrays


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("plan") / "plan.npz"
    write_plan(path, synthetic_arrays())
    read_plan(path)  # valid for the reader
    return path


@pytest.fixture(scope="module")
def recording(plan_file, tmp_path_factory):
    rrd = tmp_path_factory.mktemp("rrd") / "plan.rrd"
    counts = record_plan(plan_file, rrd)
    return rrd, counts


def read_rrd(path) -> dict[str, list]:
    """entity path -> the record batches of the recording (not the blueprint) store."""
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    (store,) = reader.recordings()
    assert len(reader.blueprints()) == 1  # the default blueprint travels with the recording
    out: dict[str, list] = {}
    for chunk in reader.stream(store=store).to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def column(batches, name) -> list:
    vals = []
    for b in batches:
        if name in b.schema.names:
            vals += b.column(name).to_pylist()
    return vals


def times(batches, timeline) -> list:
    vals = []
    for b in batches:
        if timeline in b.schema.names:
            col = b.column(timeline)
            vals += [int(v) for v in col.cast("int64").to_pylist()]
    return vals


def png_size(path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    return struct.unpack(">II", data[16:24])


# ----------------------------------------------------------------------------- tree data


def test_shown_reason_is_the_most_advanced_modes():
    for reasons, ff, want in REJECTED:
        reason, mode, step = shown_reason({"reasons": reasons, "first_fail": ff}, TREE_MODES)
        assert reason == want and step == max(ff) and mode == TREE_MODES[ff.index(max(ff))]
    # without first_fail: the first failing mode (RRR first)
    assert shown_reason({"reasons": ["ok", "rank"]}, TREE_MODES)[:2] == ("rank", "RRS")


def test_tree_view(plan_file):
    tv = tree_view(read_plan(plan_file))
    assert tv.n == 4 and tv.edges == [(0, 1), (0, 2), (2, 3)] and tv.path == [0, 1]
    assert tv.labels == ["0 init", "1 RRR", "2 RRS", "3 RRR"] and tv.goal_label == "goal RSR"
    assert sorted(r.reason for r in tv.rejected) == sorted(w for _, _, w in REJECTED)
    assert tv.candidates == 6


def test_quaternions_round_trip():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q[:4] = np.eye(4)  # w, x, y, z = 1: each branch of Shepperd's method
    q[4] = [0.0, 0.0, 0.0, -1.0]
    R = rot_from_wxyz(q)
    assert np.allclose(np.einsum("kab,kac->kbc", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    xyzw = quat_xyzw(R)
    wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    assert np.allclose(rot_from_wxyz(wxyz), R, atol=1e-12)


def test_snapshot_nodes():
    assert snapshot_nodes(["RRR"] * 4) == [0, 1, 2, 3, 4]
    seq = ["RRR"] * 10 + ["RSR"] * 10 + ["RRR"] * 10
    sel = snapshot_nodes(seq)
    assert len(sel) == MAX_SNAPSHOTS and {0, 10, 20, 30} <= set(sel) and sel == sorted(set(sel))


# ----------------------------------------------------------------------------- rerun


def test_recording_entities(recording, plan_file):
    rrd, counts = recording
    ents = read_rrd(rrd)
    model = load_hand(load_config().hand.urdf)
    want = {
        "/info",
        "/world",
        "/world/tree/nodes",
        "/world/tree/edges",
        "/world/tree/path",
        "/world/tree/goal",
        "/world/gauss/sphere",
        "/world/gauss/current",
        "/world/hand/links",
        "/world/hand/plates",
        "/world/hand/skeleton",
        "/world/object",
        "/world/object/trail",
        "/world/contacts/points",
        "/world/contacts/forces",
        "/plots/sliding",
    }
    want |= {f"/world/tree/rejected/{r.replace(' ', '_')}" for _, _, r in REJECTED}
    want |= {f"/world/gauss/{g}/{a}" for g in ("nodes", "path") for a in "xyz"}
    want |= {f"/plots/tau/{j}" for j in model.joint_names}
    want |= {
        f"/plots/{p}/f{i}" for p in ("normal_force", "tangential_force", "mode") for i in (1, 2, 3)
    }
    missing = want - set(ents)
    assert not missing, sorted(missing)
    assert counts == {**counts, "nodes": 4, "tree_edges": 3, "rejected": 3, "frames": K}


def test_recording_tree_counts(recording):
    ents = read_rrd(recording[0])
    (nodes,) = column(ents["/world/tree/nodes"], "Points3D:positions")
    assert len(nodes) == 4
    labels = column(ents["/world/tree/nodes"], "Points3D:labels")[0]
    assert labels == ["0 init", "1 RRR", "2 RRS", "3 RRR"]
    (strips,) = column(ents["/world/tree/edges"], "LineStrips3D:strips")
    assert len(strips) == 3 and all(len(s) == 2 for s in strips)
    (path,) = column(ents["/world/tree/path"], "LineStrips3D:strips")
    assert len(path) == 1 and len(path[0]) == E + 1  # root, subgoal 1, goal
    for _, _, reason in REJECTED:
        (pts,) = column(
            ents[f"/world/tree/rejected/{reason.replace(' ', '_')}"], "Points3D:positions"
        )
        assert len(pts) == 1
    for a in "xyz":
        (pts,) = column(ents[f"/world/gauss/nodes/{a}"], "Points3D:positions")
        assert len(pts) == 4
        assert np.allclose(np.linalg.norm(pts, axis=1), 1.0, atol=1e-6)  # on the unit sphere


def test_recording_animation_frames(recording, plan_file):
    plan = read_plan(plan_file)
    ents = read_rrd(recording[0])
    t_ns = np.round(plan.samples.t * 1e9).astype(np.int64)
    for path in (
        "/world/object",
        "/world/hand/plates",
        "/world/contacts/forces",
        "/world/gauss/current",
    ):
        b = ents[path]
        assert sum(x.num_rows for x in b) == K, path
        assert sorted(times(b, "sample")) == list(range(K))
        assert len(set(times(b, "time"))) == len(np.unique(plan.samples.t)) == K - (E - 1)
        assert np.allclose(sorted(times(b, "time")), t_ns, atol=2)
    centers = np.array([c[0] for c in column(ents["/world/object"], "Ellipsoids3D:centers")])
    assert np.allclose(centers, plan.samples.object_pos, atol=1e-6)
    (plates,) = column(ents["/world/hand/plates"], "Boxes3D:half_sizes")[:1]
    assert len(plates) == 3


def test_recording_time_series(recording, plan_file):
    plan = read_plan(plan_file)
    ents = read_rrd(recording[0])
    model = load_hand(load_config().hand.urdf)
    for j, name in enumerate(model.joint_names):
        b = ents[f"/plots/tau/{name}"]
        vals = [v[0] for v in column(b, "Scalars:scalars")]
        assert sorted(times(b, "sample")) == list(range(K))
        assert np.allclose(vals, plan.samples.tau[:, j])
    fn = np.einsum("kfx,kfx->kf", plan.samples.contact_force, plan.samples.contact_normal)
    mode_k = plan.edges.mode[plan.samples.edge]
    for i in range(3):
        vals = [v[0] for v in column(ents[f"/plots/normal_force/f{i + 1}"], "Scalars:scalars")]
        assert np.allclose(vals, fn[:, i])
        vals = [v[0] for v in column(ents[f"/plots/mode/f{i + 1}"], "Scalars:scalars")]
        assert vals == mode_k[:, i].astype(float).tolist()
    assert [v[0] for v in column(ents["/plots/sliding"], "Scalars:scalars")] == [0.0] * T + [
        1.0
    ] * T


def test_record_from_arrays_and_without_tree(tmp_path, plan_file):
    arrays = synthetic_arrays()  # meta as the JSON string plan_arrays makes (the `plan` path)
    plan = read_plan(plan_file)
    from jaxmanip.io.planfile import plan_model

    cfg, model = plan_model(plan)
    counts = record_plan(arrays, tmp_path / "a.rrd", cfg=cfg, model=model)
    assert (counts["nodes"], counts["tree_edges"], counts["frames"]) == (4, 3, K)
    meta = json.loads(str(arrays["meta"]))
    del meta["tree"]
    arrays["meta"] = np.array(json.dumps(meta))
    counts = record_plan(as_plan(arrays), tmp_path / "b.rrd")
    assert (counts["nodes"], counts["tree_edges"], counts["rejected"]) == (E, E - 1, 0)
    ents = read_rrd(tmp_path / "b.rrd")
    (nodes,) = column(ents["/world/tree/nodes"], "Points3D:positions")
    assert len(nodes) == E
    assert not any(p.startswith("/world/tree/rejected") for p in ents)


# ----------------------------------------------------------------------------- figures


def test_figures_exact_size(tmp_path, plan_file):
    paths = write_figures(plan_file, tmp_path / "figs", size=(733, 517))
    assert set(paths) == {"tree", "gauss", "hand", "timeseries"}
    for p in paths.values():
        assert p.is_file() and png_size(p) == (733, 517)
    assert not list((tmp_path / "figs").glob(".tmp-*"))


def test_parse_size():
    assert parse_size("1200x900") == (1200, 900) and parse_size("640X480px") == (640, 480)
    from jaxmanip.errors import JaxmanipError

    for bad in ("1200", "axb", "0x900", "1200x-1", "20000x900"):
        with pytest.raises(JaxmanipError):
            parse_size(bad)


# ----------------------------------------------------------------------------- CLI


def test_cli_figures_default_size(tmp_path, plan_file, capsys):
    out = tmp_path / "figs"
    assert main(["figures", str(plan_file), "--out", str(out)]) == 0
    for name in ("tree", "gauss", "hand", "timeseries"):
        assert png_size(out / f"{name}.png") == (1200, 900)
    assert "tree.png" in capsys.readouterr().out


def test_cli_show_rerun(tmp_path, plan_file, capsys):
    rrd = tmp_path / "x.rrd"
    assert main(["show", str(plan_file), "--rerun", str(rrd)]) == 0
    assert "/world/object" in read_rrd(rrd)
    assert str(rrd) in capsys.readouterr().out


def test_cli_show_without_display_saves_beside_plan(tmp_path, plan_file, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    plan = tmp_path / "p.npz"
    plan.write_bytes(plan_file.read_bytes())
    assert main(["show", str(plan)]) == 0
    assert (tmp_path / "p.rrd").is_file()
    out = capsys.readouterr().out
    assert f"rerun {tmp_path / 'p.rrd'}" in out


@pytest.mark.parametrize("kind", ["missing", "corrupt", "not a plan"])
@pytest.mark.parametrize("command", ["show", "figures"])
def test_cli_bad_plan_file(tmp_path, capsys, kind, command):
    plan = tmp_path / "bad.npz"
    if kind == "corrupt":
        plan.write_bytes(b"PK\x03\x04 this is not a zip file")
    elif kind == "not a plan":
        np.savez(plan, x=np.zeros(3))
    args = [command, str(plan)] + (["--out", str(tmp_path / "f")] if command == "figures" else [])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxmanip: error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "bad.rrd").exists()


def test_cli_bad_size_and_output(tmp_path, plan_file, capsys):
    assert main(["figures", str(plan_file), "--out", str(tmp_path), "--size", "big"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["show", str(plan_file), "--rerun", str(tmp_path / "nope" / "x.rrd")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
