"""The initial grasp of the paper task: plates touch, contacts on the plates, forces in the
cones hold the object against gravity, torques = Pinocchio's static torques + J^T f; and the
object's initial position from the grasp solve when ``task.init_position`` is left out."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _oracles import PinOracle

from jaxmanip import initial_grasp, initial_pose, resolve_task
from jaxmanip.cli import main
from jaxmanip.config import DEFAULT_CONFIG, load_config, load_model
from jaxmanip.errors import ConfigError, JaxmanipError

ROUNDING = 1e-12  # [N] float64 rounding of sums of a few forces of a few N (~1e-15), 1000x


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    model = load_model(cfg)
    return cfg, model, initial_grasp(cfg, model)


def test_plates_touch_inside(setup):
    cfg, model, g = setup
    assert g.feasible
    np.testing.assert_allclose(g.contacts.gap, 0.0, atol=1e-8)
    assert np.all(np.abs(g.contacts.uv) <= g.plate_half)
    # near the plate centre, at the configured place (docs/design.md, "The system")
    assert np.all(np.abs(g.contacts.uv) < 1e-3)
    r = np.hypot(g.contacts.point[:, 0], g.contacts.point[:, 1])
    np.testing.assert_allclose(r, 0.2 * np.cos(np.deg2rad(50)), atol=1e-3)
    np.testing.assert_allclose(
        g.contacts.point[:, 2], 0.3546 - 0.16 * np.sin(np.deg2rad(50)), atol=1e-3
    )
    assert np.all((g.q >= model.lower) & (g.q <= model.upper))


def test_forces_hold_object(setup):
    cfg, model, g = setup
    mu = cfg.contact.friction
    f = g.force
    assert np.all(f[:, 2] >= cfg.contact.f_min - 1e-9)
    assert np.all(np.hypot(f[:, 0], f[:, 1]) <= mu * f[:, 2] + 1e-9)
    np.testing.assert_allclose(g.margin, mu * f[:, 2] - np.hypot(f[:, 0], f[:, 1]), atol=1e-9)
    assert np.all(g.margin >= -1e-9)
    # Newton-Euler at rest (eq. 10: w = [-m g; 0] about the centre). The net wrench of the
    # contact forces is the solve's residual |S (G f - w)| (force rows in N, moment rows over
    # the grasp's length l, friction.solve_forces), which its feasible verdict bounds by
    # res_tol (|S w| + F f_min): the solver's stated accuracy (all steps run here, measured
    # 2e-15 N), not a fixed atol. The identity itself holds to float64 rounding.
    weight = cfg.object.mass * np.asarray(cfg.world.gravity)
    x0 = np.asarray(cfg.task.init_position)
    lever = g.contacts.point - x0
    length = np.sqrt(2 * np.mean(np.sum(lever**2, axis=1)) / 3)  # |G_moment|_F / |G_force|_F
    net = g.force_world.sum(0) + weight
    moment = np.cross(lever, g.force_world).sum(0)
    wrench_error = np.hypot(np.linalg.norm(net), np.linalg.norm(moment) / length)
    np.testing.assert_allclose(wrench_error, g.residual, rtol=0, atol=ROUNDING)
    F = len(f)
    assert g.residual <= cfg.solver.tol_residual * (np.linalg.norm(weight) + F * cfg.contact.f_min)


def test_torques_match_pinocchio(setup):
    cfg, model, g = setup
    orc = PinOracle(model, gravity=cfg.world.gravity)
    tau = orc.static_torques(g.q, g.contacts.point, g.force_world)
    np.testing.assert_allclose(g.tau, tau, atol=1e-9)
    np.testing.assert_allclose(g.gravity_tau, orc.gravity_torques(g.q), atol=1e-9)
    assert np.all(np.abs(g.tau) <= model.effort)


def test_grasp_cli(capsys):
    assert main(["grasp"]) == 0
    out = capsys.readouterr().out
    for fragment in (
        "joint angles",
        "f1_joint2",
        "holding forces",
        "cone margin",
        "joint torques",
        "FEASIBLE",
    ):
        assert fragment in out


# ------------------------------------------------------- task.init_position from the grasp solve


def _shape(cfg, radii=None):
    """``cfg`` with ``task.init_position`` left out (and other object radii)."""
    obj = cfg.object if radii is None else dataclasses.replace(cfg.object, radii=tuple(radii))
    return dataclasses.replace(
        cfg, object=obj, task=dataclasses.replace(cfg.task, init_position=None)
    )


def _assert_holds(cfg, model, g):
    """Every plate touching inside its face, joints within limits, the object held."""
    assert g.feasible
    assert np.all(np.abs(g.contacts.gap) < 1e-6)
    assert np.all(np.abs(g.contacts.uv) <= g.plate_half - cfg.contact.plate_margin)
    assert np.all((g.q >= model.lower) & (g.q <= model.upper))
    assert np.all(np.abs(g.tau) <= model.effort)


def test_resolve_finds_the_papers_position(setup):
    """The paper's object position (docs/design.md, "The system"; itself found by such a study)
    comes back from the joint (q, x_O) solve when init_position is left out."""
    cfg, model, g0 = setup
    bare = _shape(cfg)
    resolved = resolve_task(bare, model)
    np.testing.assert_allclose(resolved.task.init_position, (0.0, 0.0, 0.3546), atol=1e-3)
    assert abs(resolved.task.init_position[2] - 0.3546) < 1e-4
    # nothing else changes
    assert dataclasses.replace(resolved, task=bare.task) == bare
    # initial_grasp resolves by itself, and finds the paper's grasp (the paper's figures are
    # rounded: 0.1 mm, 0.01 deg; the resolved centre is 0.02 mm lower, the joints 0.02 deg apart)
    g = initial_grasp(bare, model)
    _assert_holds(cfg, model, g)
    np.testing.assert_allclose(g.q, g0.q, atol=1e-3)
    np.testing.assert_allclose(g.contacts.uv, 0.0, atol=1e-6)


@pytest.mark.parametrize("radii", [(0.18, 0.18, 0.18), (0.22, 0.18, 0.15), (0.25, 0.25, 0.2)])
def test_resolve_other_shapes(setup, radii):
    cfg, model, _ = setup
    bare = _shape(cfg, radii)
    x = np.asarray(resolve_task(bare, model).task.init_position)
    g = initial_grasp(bare, model)
    _assert_holds(cfg, model, g)
    # the contacts are at the configured object points, up to the least-squares misfit (a plate
    # normal stays in its finger's plane: exact only for bodies of revolution about z)
    az = np.deg2rad(cfg.grasp.azimuth_deg)
    el = np.deg2rad(cfg.grasp.elevation_deg)
    r = np.asarray(radii)
    p = r * np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    exact = radii[0] == radii[1]
    np.testing.assert_allclose(g.contacts.point, x + p, atol=1e-6 if exact else 2e-3)
    if exact:  # symmetric: on the z axis, every plate touching at its centre
        np.testing.assert_allclose(x[:2], 0.0, atol=1e-9)
        np.testing.assert_allclose(g.contacts.uv, 0.0, atol=1e-5)


def test_resolve_keeps_a_given_position(setup):
    cfg, model, _ = setup
    assert resolve_task(cfg, model) is cfg
    moved = dataclasses.replace(cfg, task=dataclasses.replace(cfg.task, init_position=(0, 0, 0.4)))
    assert resolve_task(moved, model) is moved


@pytest.mark.parametrize("radii", [(0.02, 0.02, 0.02), (1.0, 1.0, 1.0)])
def test_resolve_ungraspable(setup, radii):
    cfg, model, _ = setup
    with pytest.raises(ConfigError) as e:
        resolve_task(_shape(cfg, radii), model)
    assert e.value.key == "task.init_position"
    assert "give task.init_position explicitly" in str(e.value).lower()
    with pytest.raises(ConfigError, match="task.init_position"):
        initial_grasp(_shape(cfg, radii), model)


def test_initial_pose_needs_resolving(setup):
    cfg, model, _ = setup
    with pytest.raises(JaxmanipError, match="resolve_task"):
        initial_pose(_shape(cfg))
    x, _ = initial_pose(resolve_task(_shape(cfg), model))
    assert x.shape == (3,)


def test_grasp_cli_without_init_position(tmp_path, capsys):
    """`jaxmanip grasp` on a config that leaves init_position out (another object)."""
    text = DEFAULT_CONFIG.read_text()
    urdf = (DEFAULT_CONFIG.parent / "hands" / "yashima3f.urdf").resolve()
    lines = []
    for line in text.splitlines():
        if line.startswith("init_position"):
            continue
        if line.startswith("urdf ="):
            line = f'urdf = "{urdf}"'
        if line.startswith("radii ="):
            line = "radii = [0.18, 0.18, 0.15]"
        lines.append(line)
    path = tmp_path / "other.toml"
    path.write_text("\n".join(lines) + "\n")
    assert load_config(path).task.init_position is None
    assert main(["grasp", "--config", str(path)]) == 0
    out = capsys.readouterr().out
    assert "from the grasp solve" in out and "FEASIBLE" in out
