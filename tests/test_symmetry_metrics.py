"""The symmetry metrics (rotlearn.symmetry_metrics) on hand-computed cases, with the tetrahedral group T.

T (12 rotations) is built here from its quaternions: the identity, the half-turns about x, y, z and the
eight third-turns about the cube diagonals, ``(+-1, +-1, +-1, 1) / 2`` (xyzw); its closure is checked.
A tight Bingham component at ``q0``, ``A = c (I - q0 q0^T)``, has the S^3 normaliser
``N(c) = 4 pi int_0^pi exp(-c sin^2 t) sin^2 t dt`` (t: the angle from ``q0`` on S^3, ``4 pi sin^2 t`` the area
of its level sets), computed here by scipy's quadrature, and the Haar density ``2 pi^2 exp(-c sin^2 t) / N(c)``.
"""
import itertools
import math

import numpy as np
import pytest
import torch
from scipy.integrate import quad

from rotlearn.representations import build_representation
from rotlearn.so3 import angular_distance_deg, symmat_to_theta, unitquat_to_rotmat, unitquat_to_symmat
from rotlearn.symmetry_metrics import (
    LOG_PI2,
    equivalent_log_likelihood,
    nearest_angle_deg,
    symmetry_outputs,
    symmetry_summary,
)

F64 = torch.float64
LOG_2PI2 = math.log(2 * math.pi ** 2)
C = 1.0e4  # concentration of a tight component


def tetrahedral_quats() -> torch.Tensor:
    """(12, 4) unit quaternions (xyzw) of the rotation group T of the tetrahedron."""
    q = [[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]
    q += [[a / 2, b / 2, c / 2, 0.5] for a, b, c in itertools.product([1, -1], repeat=3)]
    return torch.tensor(q, dtype=F64)


def tetrahedral_group() -> torch.Tensor:
    """(12, 3, 3) the rotations of T, the identity first."""
    return unitquat_to_rotmat(tetrahedral_quats())


def tight_params(quats: torch.Tensor, c: float = C, logits: torch.Tensor | None = None) -> torch.Tensor:
    """rep A_mix parameters (k * 11,) of components ``A_j = c (I - q_j q_j^T)`` with the given logits (default equal)."""
    theta = c * symmat_to_theta(unitquat_to_symmat(quats))
    logits = torch.zeros(len(quats), dtype=F64) if logits is None else logits
    return torch.cat([theta, logits[:, None]], -1).flatten()


def log_tight_density(c: float, t: float) -> float:
    """Haar log-density of the tight component at S^3 angle ``t`` from its mode (module docstring)."""
    N = 4 * math.pi * quad(lambda s: math.exp(-c * math.sin(s) ** 2) * math.sin(s) ** 2, 0, math.pi,
                           points=[math.pi / 2], limit=200)[0]
    return LOG_2PI2 - c * math.sin(t) ** 2 - math.log(N)


def test_the_group_is_closed():
    q = tetrahedral_quats()
    R = tetrahedral_group()
    products = (R[:, None] @ R[None]).reshape(-1, 3, 3)
    nearest = nearest_angle_deg(products[None], R[None])[0]
    assert len(q) == 12 and float(nearest.max()) < 1e-5  # every product is an element
    pairwise = angular_distance_deg(R[:, None], R[None]) + 360 * torch.eye(12, dtype=F64)
    assert float(pairwise.min()) == pytest.approx(120.0, abs=1e-6)  # distinct elements: third- or half-turns apart


def belief_batch(target_index: int = 0):
    """A batch of two samples with target T[target_index] and T as the equivalents (first = target)."""
    G = tetrahedral_group()
    order = [target_index] + [i for i in range(12) if i != target_index]
    equivalents = G[order][None].expand(2, 12, 3, 3)
    return {"target": G[target_index][None].expand(2, 3, 3), "equivalents": equivalents,
            "n_equivalents": torch.tensor([12, 12]), "shape": torch.tensor([0, 1])}


def test_uniform_over_the_group_by_hand():
    """A mixture of 12 tight components at T's elements, equal weights: every equivalent has density
    ``p_tight(0) / 12`` (the other components contribute exp(-0.75 c) = 0), so the sym log-likelihood is
    ``log p_tight(0) - log 12``; the mode is an element (sym error 0); the spread is E[angle] of one tight
    component: the rotation angle ``2 t`` under density ``exp(-c sin^2 t) sin^2 t``, by quadrature."""
    rep = build_representation("A_mix", k=12)
    params = tight_params(tetrahedral_quats())[None].expand(2, -1)
    batch = belief_batch(3)
    out = symmetry_outputs(rep, params, rep.mode(params), batch)
    expected = log_tight_density(C, 0.0) - math.log(12)
    assert torch.allclose(out["sym_log_likelihood"], torch.full((2,), expected, dtype=F64), atol=1e-6)
    assert float(out["sym_err_deg"].max()) < 1e-3
    w = lambda t: math.exp(-C * math.sin(t) ** 2) * math.sin(t) ** 2  # noqa: E731
    mean_angle = math.degrees(quad(lambda t: 2 * t * w(t), 0, 0.2)[0] / quad(w, 0, 0.2)[0])  # 1.29 deg
    assert float(out["sym_spread_deg"].mean()) == pytest.approx(mean_angle, rel=0.08)  # 128 draws: SE 4%


def test_delta_at_one_member_by_hand():
    """One tight component at the identity (rep A): the equivalents are at S^3 angles 0 (the identity),
    90 deg (3 half-turns: sin^2 = 1) and 60 deg (8 third-turns: sin^2 = 3/4), so the sym log-likelihood
    is ``log p_tight(0) - (3 + 8 * 0.75) c / 12``; the mode is the identity: sym error 0 for any target
    of the set while the point error to a third-turn target is 120 deg; spread: the identity's one circle."""
    rep = build_representation("A")
    params = C * symmat_to_theta(unitquat_to_symmat(tetrahedral_quats()[0]))[None].expand(2, -1)
    batch = belief_batch(5)  # target: a third-turn
    ll = equivalent_log_likelihood(rep, params, batch["equivalents"], batch["n_equivalents"])
    assert torch.allclose(ll, torch.full((2,), log_tight_density(C, 0.0) - 9 * C / 12, dtype=F64), rtol=1e-9)
    assert float(ll[0]) == pytest.approx(float(rep.log_prob(params[0], batch["equivalents"][0]).mean()), rel=1e-12)
    out = symmetry_outputs(rep, params, rep.mode(params), batch)
    assert float(out["sym_err_deg"].max()) < 1e-3
    point_err = nearest_angle_deg(rep.mode(params)[:, None], batch["target"][:, None])[:, 0]
    assert torch.allclose(point_err, torch.full((2,), 120.0, dtype=F64), atol=1e-3)
    assert float(out["sym_spread_deg"].mean()) < 3.0


def test_padding_is_ignored_and_counts_are_respected():
    """Padded equivalents (repeats of the first) are left out of the mean; n_equivalents = 1 is the target alone."""
    rep = build_representation("A")
    G = tetrahedral_group()
    params = rep.from_rotmat(G[1])[None] * 3.0  # the padding (G[0]) is less likely than G[1]: the mean would move
    padded = torch.cat([G[:4], G[:1].expand(8, 3, 3)])[None]
    ll = equivalent_log_likelihood(rep, params, padded, torch.tensor([4]))
    assert float(ll) == pytest.approx(float(rep.log_prob(params[0], G[:4]).mean()), rel=1e-12)
    ll1 = equivalent_log_likelihood(rep, params, padded, torch.tensor([1]))
    assert float(ll1) == pytest.approx(float(rep.log_prob(params[0], G[0])), rel=1e-12)


def test_summary_keys_per_shape_and_ipdf_convention():
    """Overall and per-shape keys; the IPDF value is rotlearn's minus log(pi^2) = 2.29; errors by hand."""
    res = {"sym_err_deg": torch.tensor([1.0, 20.0, 3.0, 40.0], dtype=F64), "shape": torch.tensor([0, 0, 2, 2]),
           "sym_log_likelihood": torch.tensor([1.0, 2.0, 3.0, 5.0], dtype=F64),
           "sym_spread_deg": torch.tensor([2.0, 4.0, 6.0, 8.0], dtype=F64)}
    m = symmetry_summary("test", res, ["tet", "cube", "icosa"])
    assert LOG_PI2 == pytest.approx(2.2894597716988, abs=1e-12)
    assert m["test/sym/log_likelihood"] == 2.75 and m["test/sym/log_likelihood_ipdf"] == pytest.approx(2.75 - LOG_PI2)
    assert m["test/sym/acc15_pct"] == 50.0 and m["test/sym/spread_deg"] == 5.0
    assert m["test/tet/sym/log_likelihood"] == 1.5 and m["test/icosa/sym/log_likelihood"] == 4.0
    assert m["test/tet/sym/acc15_pct"] == 50.0 and m["test/icosa/sym/spread_deg"] == 7.0
    assert m["test/tet/sym/err_median_deg"] in (1.0, 20.0)  # torch's median of two: the lower one
    assert not any(k.startswith("test/cube/") for k in m)  # no samples of that shape
    point = symmetry_summary("val", {"sym_err_deg": res["sym_err_deg"]})
    assert set(point) == {"val/sym/err_median_deg", "val/sym/acc15_pct"}  # a point representation
    assert symmetry_summary("val", {"err_deg": res["sym_err_deg"]}) == {}  # no equivalence sets


def test_point_representation_gets_the_error_only():
    rep = build_representation("6D")
    G = tetrahedral_group()
    params = rep.from_rotmat(G[[2, 7]])
    out = symmetry_outputs(rep, params, rep.to_rotmat(params), belief_batch(0))
    assert set(out) == {"sym_err_deg", "shape"} and float(out["sym_err_deg"].max()) < 1e-3
    assert not np.isnan(out["sym_err_deg"].numpy()).any()


def test_sample_outputs_carry_the_sym_outputs_only_with_equivalents():
    from rotlearn.module import RotationModule

    batch = {k: v.float() if v.is_floating_point() else v for k, v in belief_batch(2).items()}  # float32, as data
    batch.update(input=torch.randn(2, 16, 3, generator=torch.Generator().manual_seed(0)), index=torch.tensor([4, 5]))
    belief = RotationModule(rep="A_mix", rep_kwargs={"k": 2}, loss="nll", model="pointnet", input_shape=(16, 3)).eval()
    point = RotationModule(rep="6D", model="pointnet", input_shape=(16, 3)).eval()
    with torch.no_grad():
        out = belief.sample_outputs(batch)
        assert {"sym_log_likelihood", "sym_spread_deg", "sym_err_deg", "shape"} <= set(out)
        params = out["params"].double()
        expected = belief.rep.log_prob(params[:, None], batch["equivalents"].double()).mean(-1)
        assert torch.allclose(out["sym_log_likelihood"], expected, atol=1e-9)
        assert {"sym_err_deg", "shape"} <= set(point.sample_outputs(batch)) and "sym_log_likelihood" not in point.sample_outputs(batch)
        plain = {k: v for k, v in batch.items() if k not in ("equivalents", "n_equivalents")}
        assert not any(k.startswith("sym_") for k in belief.sample_outputs(plain))


@pytest.mark.slow
def test_symsol_run_reports_sym_metrics_per_shape_and_draws_beliefs(tmp_path):
    """train.py on a tiny data=symsol (points, tet and cone), then eval.py (beliefs.png) and scripts/plot_belief.py."""
    import json

    from conftest import QUIET_CLI, run_script

    data = ["data=symsol", "data.input=points", "model=pointnet", "data.shapes=[tet,cone]", "data.n_train=32",
            "data.n_val=8", "data.n_test=8", "data.n_points=64", "data.batch_size=16", "data.eval_batch_size=16",
            f"data.cache_dir={tmp_path / 'cache'}"]
    run = tmp_path / "run"
    done = run_script("train.py", *data, *QUIET_CLI, "rep=A_mix", "rep.k=3", "loss=nll", "trainer.max_epochs=1",
                      "ood=none", f"hydra.run.dir={run}")
    assert done.returncode == 0, done.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    for prefix in ("test/sym", "test/tet/sym", "test/cone/sym"):
        for stat in ("log_likelihood", "log_likelihood_ipdf", "spread_deg", "err_median_deg", "acc15_pct"):
            assert f"{prefix}/{stat}" in metrics, (prefix, stat)
    ckpt = run / "checkpoints" / "last.ckpt"
    done = run_script("eval.py", f"ckpt_path={ckpt}", "ood=none", f"hydra.run.dir={tmp_path / 'eval'}")
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "eval" / "beliefs.png").is_file()
    done = run_script("scripts/plot_belief.py", f"ckpt_path={ckpt}", "n=3", "source=grid", f"out={tmp_path / 'b.png'}")
    assert done.returncode == 0 and (tmp_path / "b.png").is_file(), done.stderr[-3000:]
    done = run_script("scripts/plot_belief.py", f"ckpt_path={ckpt}", "source=histogram")
    assert done.returncode == 1 and "source='histogram' is not valid; allowed: samples, grid" in done.stderr


def _best_sym_log_likelihood(rep, equivalents: torch.Tensor, starts: int = 2, steps: int = 200) -> float:
    """The highest ``equivalent_log_likelihood`` of one belief of ``rep`` on ``equivalents`` (K, 3, 3) that Adam
    finds from ``starts`` random parameters (float64)."""
    gen = torch.Generator().manual_seed(0)
    n = torch.tensor([len(equivalents)])
    best = -math.inf
    for _ in range(starts):
        x = (3.0 * torch.randn(1, rep.n_params, generator=gen, dtype=F64)).requires_grad_()
        opt = torch.optim.Adam([x], lr=0.3)
        for _ in range(steps):
            opt.zero_grad()
            loss = -equivalent_log_likelihood(rep, x, equivalents[None], n).sum()
            loss.backward()
            opt.step()
        with torch.no_grad():
            best = max(best, float(equivalent_log_likelihood(rep, x, equivalents[None], n)))
    return best


@pytest.mark.parametrize("name", ["A", "fisher"])
def test_one_bingham_cannot_beat_uniform_on_the_cylinder_but_can_on_the_cone(name):
    """The cylinder's equivalents (two circles of rotations: about its axis, and those composed with a
    half-turn) are, as unit quaternions, two orthogonal great circles of S^3, so the mean of ``q q^T`` over
    them is ``I / 4``, the uniform belief's: for any Bingham ``exp(-q^T A q) / N(A)`` the mean log density
    over the set is ``-tr(A)/4 - log N(A) <= 0`` by Jensen (``log N(A) >= -E_uniform[q^T A q]``), i.e. never above
    the uniform belief's 0. The cone's single circle has no such bound. Checked here by optimisation, not by
    the formula: the best single Bingham Adam finds scores <= 1e-6 on the cylinder and > 3 nats on the cone
    (and a two-component mixture, one per circle, scores > 3 on the cylinder)."""
    from rotlearn.data.symsol_shapes import symmetry_group

    R0 = unitquat_to_rotmat(torch.tensor([0.3, -0.5, 0.1, 0.8], dtype=F64) / math.sqrt(0.99))
    cyl = R0 @ torch.from_numpy(symmetry_group("cyl"))
    cone = R0 @ torch.from_numpy(symmetry_group("cone"))
    rep = build_representation(name)
    assert _best_sym_log_likelihood(rep, cyl) <= 1e-6
    assert _best_sym_log_likelihood(rep, cone) > 3.0
    mix = build_representation("A_mix", k=2)
    assert _best_sym_log_likelihood(mix, cyl) > 3.0
