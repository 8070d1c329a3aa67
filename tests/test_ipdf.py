"""rep=ipdf (Implicit-PDF) through the belief interface, against independent oracles.

The main oracle: an ipdf whose scorer computes ``tr(F^T R) + 50`` (one hidden unit, always active, the 9
entries of R unencoded) has, at the grid's points, the matrix Fisher density of F, so its log_prob, normaliser,
entropy, mode and samples are checked against ``rep=fisher`` (whose normaliser test_belief.py checks
against quadrature); between the points the belief is constant on each point's Voronoi cell.
A randomly initialised scorer (smooth, several local maxima) checks the generic properties: mass 1 by
Monte Carlo over Haar, the mode against finer grids, the HDR mass against importance sampling.
"""
import json
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from conftest import QUIET_CLI, TINY_SYNTHETIC, run_script
from rotlearn import build_representation
from rotlearn.calibration import fit_temperature, mean_log_likelihood
from rotlearn.errors import ConfigError
from rotlearn.losses import build_loss
from rotlearn.module import RotationModule
from rotlearn.predictions import RotationPrediction
from rotlearn.representations.ipdf import ImplicitPDF
from rotlearn.so3 import angular_distance_deg, random_rotmat, rotvec_to_rotmat
from rotlearn.so3.grids import so3_grid

F64 = torch.float64
BIAS = 50.0  # keeps the fisher-shaped scorer's hidden unit active: |tr(F^T R)| <= s1 + s2 + |s3| < 50


def haar(n: int, seed: int) -> torch.Tensor:
    """(n, 3, 3) Haar rotations from scipy, float64."""
    return torch.from_numpy(Rotation.random(n, random_state=seed).as_matrix())


def fisher_matrix(s, seed: int = 7) -> torch.Tensor:
    """(3, 3) ``U diag(s) V^T`` with scipy-random rotations U, V."""
    U, V = Rotation.random(2, random_state=seed).as_matrix()
    return torch.from_numpy(U @ np.diag(s) @ V.T)


def fisher_shaped(F: torch.Tensor, eval_grid: int = 2) -> ImplicitPDF:
    """An ipdf (features=1, float64) whose logit is ``tr(F^T R) + BIAS``: the matrix Fisher belief of ``F``."""
    rep = ImplicitPDF(features=1, hidden=[1], frequencies=0, eval_grid=eval_grid).double()
    with torch.no_grad():
        rep.feature_in.weight.zero_()
        rep.feature_in.bias.fill_(BIAS)
        rep.rotation_in.weight.copy_(F.reshape(1, 9))
        rep.scorer[-1].weight.fill_(1.0)
        rep.scorer[-1].bias.zero_()
    return rep.eval()


def random_scorer(seed: int = 0, eval_grid: int = 2, **kwargs) -> ImplicitPDF:
    """A randomly initialised float64 ipdf with 8 features and two hidden layers of 32."""
    torch.manual_seed(seed)
    return ImplicitPDF(features=8, hidden=[32, 32], eval_grid=eval_grid, **kwargs).double().eval()


X1 = torch.zeros(1, dtype=F64)
FISHER = build_representation("fisher")


def test_fisher_shaped_scorer_has_the_matrix_fisher_density():
    """log_prob = tr(F^T R) - log c(F) at the grid's points (grid normaliser error 5.8e-4 measured at level 2)
    and, at any rotation, the value of its nearest grid point (the smallest angle, computed here in float64);
    entropy within 2e-3 of the Fisher entropy; dispersion = entropy. Catches a missing log N, a normaliser
    over the wrong grid, a density not Haar-normalised or read at the wrong point."""
    F = fisher_matrix((2.0, 1.0, -0.5))
    rep = fisher_shaped(F)
    grid = so3_grid(2)
    assert torch.allclose(rep.log_prob(X1, grid[:50]), FISHER.log_prob(F.reshape(9), grid[:50]), atol=2e-3)
    R = haar(200, 1)
    angle = torch.acos(((torch.einsum("gij,nij->ng", grid, R) - 1) / 2).clamp(-1, 1))
    assert torch.equal(rep.log_prob(X1, R), rep.log_prob(X1, grid[angle.argmin(-1)]))
    assert not torch.allclose(rep.log_prob(X1, R), FISHER.log_prob(F.reshape(9), R), atol=2e-3)
    assert float(rep.entropy(X1)) == pytest.approx(float(FISHER.entropy(F.reshape(9))), abs=2e-3)
    assert torch.equal(rep.dispersion(X1), rep.entropy(X1))
    assert rep.belief_summary(X1)["entropy"] == rep.entropy(X1)


def test_normalisation_converges_with_grid_size():
    """|log normaliser(grid) - log c(F)| falls by ~4x per level for a smooth belief and faster once the cells
    resolve a sharp one (s = 50: 1.8, 0.11, 1.2e-5 nats at levels 1, 2, 3 measured); <= 1e-3 at level 3."""
    for s in ((20.0, 10.0, 5.0), (50.0, 50.0, 50.0)):
        F = fisher_matrix(s)
        rep = fisher_shaped(F, eval_grid=3)
        exact = float(FISHER.log_normalizer(F.reshape(9))) + BIAS
        errors = []
        for level in (1, 2, 3):
            logits = rep.grid_logits(X1, level)
            errors.append(abs(float(torch.logsumexp(logits, -1)) - math.log(logits.shape[-1]) - exact))
        assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-3, (s, errors)


def test_mean_log_likelihood_by_level_converges_to_the_exact_density():
    """The N -> 8N check (scripts/grid_error.py) on the matrix Fisher scorer: the piecewise-constant belief's mean
    log-likelihood at rotations drawn from the Fisher approaches the exact mean of log p (FISHER.log_prob) level by
    level; eval_grid is restored; levels below the minimum are refused."""
    F = fisher_matrix((8.0, 4.0, 2.0))
    rep = fisher_shaped(F, eval_grid=2)
    R = FISHER.sample(F.reshape(9), 200, generator=torch.Generator().manual_seed(3))
    x = X1.expand(len(R), 1)
    exact = float(FISHER.log_prob(F.reshape(9), R).mean())
    by_level = rep.mean_log_likelihood_by_level(x, R, [2, 3, 4], scales=(1.0, 0.5))
    errors = [abs(by_level[level][0] - exact) for level in (2, 3, 4)]
    assert errors[0] > errors[1] > errors[2] and errors[2] < 0.02, errors  # measured 0.071, 0.045, 0.011
    assert rep.eval_grid == 2
    for j, scale in enumerate((1.0, 0.5)):
        assert by_level[2][j] == pytest.approx(float(rep.log_prob(x, R, scale=scale).double().mean()), abs=1e-12)
    with pytest.raises(ConfigError, match="grid levels must be integers >= 2"):
        rep.mean_log_likelihood_by_level(x[:2], R[:2], [3, 1])
    assert rep.eval_grid == 2


def test_grid_error_script_options():
    """scripts/grid_error.py's argument checks name the bad option (no checkpoint needed)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("grid_error", Path(__file__).parents[1] / "scripts" / "grid_error.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    options, overrides = script.parse(["ckpt_path=a.ckpt", "levels=3,4,5", "scale=0.25", "data.n_test=4"])
    assert options["levels"] == [3, 4, 5] and options["scale"] == 0.25 and overrides == ["data.n_test=4"]
    for argv, message in ((["n=5"], "ckpt_path is missing"), (["ckpt_path=a", "levels=3;4"], "comma-separated"),
                          (["ckpt_path=a", "n=0"], "n must be >= 1"), (["ckpt_path=a", "scale=-1"], "scale > 0"),
                          (["ckpt_path=a", "oops"], "not key=value")):
        with pytest.raises(ConfigError, match=message):
            script.parse(argv)


def test_eval_py_eval_grid_is_checked():
    """eval.py's eval_grid: set on rep ipdf; refused for a representation without a grid and below the minimum."""
    from rotlearn.evaluate import set_eval_grid

    rep = random_scorer(eval_grid=2)
    set_eval_grid(rep, None)
    assert rep.eval_grid == 2
    set_eval_grid(rep, 4)
    assert rep.eval_grid == 4
    for bad_rep, level, message in ((build_representation("A"), 3, "rep='A' has no grid"),
                                    (rep, 1, "eval_grid must be a grid level >= 2"), (rep, "3", "got '3'")):
        with pytest.raises(ConfigError, match=message):
            set_eval_grid(bad_rep, level)
    assert rep.eval_grid == 4


def test_log_prob_integrates_to_one_and_entropy_over_haar():
    """E_Haar[p] = 1 within 4 standard errors + 0.01 (the Voronoi cells' volumes are 1 / N to ~1 %), by Monte Carlo over
    1e5 scipy rotations, for a random scorer at temperature 10; E_Haar[-p log p] against the grid entropy;
    the density never exceeds log N."""
    rep = random_scorer()
    x = torch.randn(8, generator=torch.Generator().manual_seed(1), dtype=F64)
    with torch.no_grad():
        lp = rep.log_prob(x, haar(100_000, 2), scale=10.0)
    p = lp.exp()
    se = float(p.std()) / math.sqrt(len(p))
    assert float(p.max()) > 3  # a belief far from uniform
    assert abs(float(p.mean()) - 1) < 4 * se + 0.01
    assert float(lp.max()) <= math.log(4608)
    h = -(p * lp)
    assert abs(float(h.mean()) - float(rep.entropy(x, scale=10.0))) < 4 * float(h.std()) / math.sqrt(len(h)) + 0.02
    assert float(rep.entropy(x, scale=10.0)) < 0


def test_uniform_belief_is_zero():
    rep = random_scorer()
    with torch.no_grad():
        rep.scorer[-1].weight.zero_()
    x = torch.randn(3, 8, generator=torch.Generator().manual_seed(2), dtype=F64)
    R = haar(3, 3)
    assert torch.allclose(rep.log_prob(x, R), torch.zeros(3, dtype=F64), atol=1e-12)
    assert torch.allclose(rep.entropy(x), torch.zeros(3, dtype=F64), atol=1e-12)
    assert torch.allclose(rep.dispersion(x), torch.zeros(3, dtype=F64), atol=1e-12)
    assert torch.allclose(rep.hdr_mass(x, R), torch.full((3,), 0.5, dtype=F64), atol=1e-12)  # all ties: half


def test_mode_is_the_density_maximum():
    """Fisher-shaped: the mode is F's special orthogonalisation within 0.5 degrees (0.29 measured at the
    flattest case). Random scorer (several local maxima): no refinement gives the grid argmax; the refined
    mode's logit is at least the grid maximum and the maximum of a brute-force search over the ball of the
    grid's covering radius (13 degrees) around the argmax, rotation vectors 1 degree apart."""
    for s in ((2.0, 1.0, -0.5), (20.0, 10.0, 5.0)):
        F = fisher_matrix(s, seed=11)
        assert float(angular_distance_deg(fisher_shaped(F).mode(X1), FISHER.mode(F.reshape(9)))) < 0.5
    rep = random_scorer(mode_refine_steps=0)
    x = torch.randn(6, 8, generator=torch.Generator().manual_seed(4), dtype=F64)
    logits = rep.grid_logits(x)
    start = so3_grid(2)[logits.argmax(-1)]
    assert torch.allclose(rep.mode(x), start, atol=1e-12)
    rep.mode_refine_steps = 10
    refined = rep.logit(x, rep.mode(x)).detach()
    assert (refined > logits.max(-1).values).all()
    radius = math.radians(13.0)
    t = torch.arange(-radius, radius + 1e-9, math.radians(1.0), dtype=F64)
    v = torch.stack(torch.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    v = v[v.norm(dim=-1) <= radius]
    with torch.no_grad():
        brute = torch.stack([rep.logit(x[i], start[i] @ rotvec_to_rotmat(v)).max() for i in range(len(x))])
    assert (refined >= brute - 1e-7).all(), refined - brute


def test_samples_follow_the_density():
    """Fisher-shaped at level 3: the mean of 2e4 samples against E[R] = d log c / dF (autograd through the
    Fisher normaliser) within 5 standard errors + 0.006 (the piecewise-constant belief's bias: 0.0047
    measured at level 3, 0.016 at level 2). Samples are rotations, reproducible from the generator."""
    F = fisher_matrix((2.0, 1.0, -0.5))
    rep = fisher_shaped(F, eval_grid=3)
    R = rep.sample(X1, 20_000, generator=torch.Generator().manual_seed(0))
    assert R.shape == (20_000, 3, 3) and R.dtype == F64
    assert torch.allclose(R @ R.mT, torch.eye(3, dtype=F64).expand_as(R), atol=1e-12)
    f = F.reshape(9).clone().requires_grad_()
    (expected,) = torch.autograd.grad(FISHER.log_normalizer(f), f)
    se = R.flatten(-2).std(0) / math.sqrt(len(R))
    assert ((R.flatten(-2).mean(0) - expected).abs() < 5 * se + 0.006).all()
    assert torch.equal(rep.sample(X1, 5, generator=torch.Generator().manual_seed(3)),
                       rep.sample(X1, 5, generator=torch.Generator().manual_seed(3)))
    x = torch.randn(2, 4, 8, dtype=F64)
    assert random_scorer().sample(x, 3, generator=torch.Generator().manual_seed(1)).shape == (2, 4, 3, 3, 3)


def test_samples_are_haar_uniform_in_their_voronoi_cell():
    """The points drawn in one cell (grid level 2) have it as their nearest grid point (angles computed here
    in float64) and the law of Haar rotations whose nearest point it is: their angle to the cell's point
    against that of the scipy rotations (of 3e6; those within 20 degrees tested) that fall in the cell, Kolmogorov-Smirnov p > 1e-3. Catches
    a point drawn from a ball or a parametric cell instead of the Voronoi cell."""
    from scipy import stats

    rep = random_scorer()
    grid = so3_grid(2)
    cell = 1234
    drawn = rep._uniform_in_cells(torch.full((3000,), cell), torch.Generator().manual_seed(3))

    def angle_to_point(R):
        return torch.acos(((torch.einsum("ij,nij->n", grid[cell], R) - 1) / 2).clamp(-1, 1))

    oracle = haar(3_000_000, 4)
    oracle = oracle[angle_to_point(oracle) < math.radians(20.0)]  # beyond the cell's reach (12.7 deg measured)
    oracle = oracle[torch.einsum("gij,nij->ng", grid, oracle).argmax(-1) == cell]

    nearest = torch.einsum("gij,nij->ng", grid, drawn).argmax(-1)
    assert (nearest == cell).all() and len(oracle) > 400
    assert stats.ks_2samp(angle_to_point(drawn).numpy(), angle_to_point(oracle).numpy()).pvalue > 1e-3


def test_hdr_mass_against_importance_sampling():
    """The exact grid HDR mass against self-normalised importance sampling from 1e5 Haar rotations (weights
    p; the draws denser than the target count 1, those in cells as dense 1/2), bound 0.03; the mode's mass
    is half its cell's (the densest)."""
    rep = random_scorer()
    x = torch.randn(8, generator=torch.Generator().manual_seed(5), dtype=F64)
    Rs = haar(100_000, 6)
    with torch.no_grad():
        lp = rep.log_prob(x, Rs, scale=10.0)
    w = (lp - lp.max()).exp()
    targets = torch.cat([rep.mode(x)[None], haar(5, 7)])
    mass = rep.hdr_mass(x, targets, scale=10.0)
    oracle = torch.stack([(w * ((lp > t) + 0.5 * (lp == t))).sum() / w.sum()
                          for t in rep.log_prob(x, targets, scale=10.0)])
    assert mass.shape == (6,)
    assert float(mass[0]) == pytest.approx(0.5 * float(rep.cell_masses(x, scale=10.0).max()), abs=1e-12)
    assert torch.allclose(mass, oracle, atol=0.03)
    assert float((oracle[1:] - 0.5).abs().max()) > 0.1  # targets of different masses: the check is not vacuous


def test_scale_is_a_temperature_on_the_logits():
    """Fisher-shaped: the belief at scale s is the Fisher belief of s F (per-sample tensor or float), at grid points."""
    F = fisher_matrix((2.0, 1.0, -0.5))
    rep = fisher_shaped(F, eval_grid=3)
    R = so3_grid(3)[torch.randint(0, 36_864, (4,), generator=torch.Generator().manual_seed(8))]
    s = torch.tensor([0.5, 1.0, 2.0, 4.0], dtype=F64)
    x = X1.expand(4, 1)
    # The logit is tr(F^T R) + BIAS: the scaled bias cancels in the normalisation.
    assert torch.allclose(rep.log_prob(x, R, scale=s), FISHER.log_prob(s[:, None] * F.reshape(9), R), atol=2e-3)
    assert torch.allclose(rep.entropy(x, scale=s), FISHER.entropy(s[:, None] * F.reshape(9)), atol=5e-3)
    assert float(rep.log_prob(X1, R[0], scale=2.0)) == pytest.approx(float(FISHER.log_prob(2 * F.reshape(9), R[0])),
                                                                      abs=2e-3)
    assert torch.equal(rep.mode(x), rep.mode(x))
    with pytest.raises(ValueError, match="scale must be > 0"):
        rep.log_prob(X1, R[0], scale=0.0)
    with pytest.raises(ValueError, match="scale must be > 0"):
        rep.entropy(x, scale=-s)


def test_training_log_prob_is_the_softmax_among_random_queries():
    """In train() mode, for features with gradient: log_softmax over [target, train_queries - 1 Haar draws of
    the global generator] + log(train_queries), recomputed here from the same draws. Catches a target left out
    of the softmax or a missing log N; in eval() mode the same features give the grid density."""
    rep = random_scorer(train_queries=64).train()
    x = torch.randn(3, 8, generator=torch.Generator().manual_seed(6), dtype=F64, requires_grad=True)
    R = haar(3, 9)
    torch.manual_seed(123)
    value = rep.log_prob(x, R)
    torch.manual_seed(123)
    queries = random_rotmat(63, dtype=F64)
    logits = torch.cat([rep.logit(x, R)[:, None], rep.query_logits(x, queries)], -1)
    assert torch.allclose(value, logits.log_softmax(-1)[:, 0] + math.log(64), atol=1e-12)
    assert value.requires_grad
    rep.eval()
    assert torch.allclose(rep.log_prob(x, R), rep.log_prob(x.detach(), R), atol=1e-12)
    assert not torch.allclose(rep.log_prob(x, R), value)
    nll = build_loss("nll")
    assert torch.equal(nll(RotationPrediction(rep, x.detach()), R), -rep.log_prob(x.detach(), R))


def test_gradcheck_of_both_log_probs_in_the_features():
    """Finite differences against autograd (float64) of the training estimate (its queries drawn from a
    fixed seed) and of the grid density: catches a part of either that drops the features' gradient."""
    rep = random_scorer(train_queries=32)
    x = torch.randn(2, 8, generator=torch.Generator().manual_seed(12), dtype=F64, requires_grad=True)
    R = haar(2, 12)

    def training(features):
        torch.manual_seed(0)
        return rep.log_prob(features, R)

    rep.train()
    assert torch.autograd.gradcheck(training, (x,))
    rep.eval()
    assert torch.autograd.gradcheck(lambda features: rep.log_prob(features, R), (x,))


def test_grid_logits_are_reused_only_for_the_same_values_and_weights():
    """One grid pass serves the mode, log-likelihood, entropy and HDR mass of a batch (also through
    ``detach()``); changing the features in place or the scorer's weights recomputes them."""
    rep = random_scorer()
    x = torch.randn(3, 8, generator=torch.Generator().manual_seed(13), dtype=F64)
    with torch.no_grad():
        first = rep.grid_logits(x)
        assert rep.grid_logits(x.detach()) is first
        x.add_(0.5)
        moved = rep.grid_logits(x)
        assert moved is not first and torch.equal(moved, rep.query_logits(x, so3_grid(2)))
        rep.scorer[-1].bias.add_(1.0)
        assert torch.allclose(rep.grid_logits(x), moved + 1.0)


def small_module(**rep_kwargs) -> RotationModule:
    torch.manual_seed(0)
    return RotationModule(rep="ipdf", loss="nll", model="pointnet", input_shape=(16, 6),
                          rep_kwargs={"features": 16, "hidden": [32], "eval_grid": 2, "train_queries": 128, **rep_kwargs},
                          model_kwargs={"point_channels": [16, 32], "head_channels": [32]})


def test_gradients_reach_the_scorer_and_the_network():
    module = small_module().train()
    names = {n for n, _ in module.named_parameters()}
    assert {"rep.feature_in.weight", "rep.rotation_in.weight", "rep.scorer.1.weight"} <= names
    batch = {"input": torch.randn(4, 16, 6), "target": haar(4, 10).float()}
    loss, _, _ = module._step(batch)
    loss.mean().backward()
    for name, p in module.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_checkpoint_state_restores_the_scorer():
    """The scorer's weights are in the module's state dict: a fresh module loading it scores as the first."""
    trained = small_module().eval()
    with torch.no_grad():
        for p in trained.rep.parameters():
            p.add_(0.1)
    fresh = small_module().eval()
    x, R = torch.randn(2, 16), haar(2, 11).float()
    assert not torch.allclose(fresh.rep.log_prob(x, R), trained.rep.log_prob(x, R))
    fresh.load_state_dict(trained.state_dict())
    assert torch.equal(fresh.rep.log_prob(x, R), trained.rep.log_prob(x, R))


def test_point_losses_coarse_grids_and_bad_options_are_refused():
    for loss, kwargs, message in (("chordal", {}, "got loss=chordal"), ("quat", {}, "got loss=quat"),
                                  ("angular", {}, "got loss=angular"),
                                  ("nll", {"chordal_weight": 0.5}, "with loss.chordal_weight=0.5")):
        with pytest.raises(ConfigError, match=f"rep=ipdf trains by its likelihood alone.*loss=nll.*{message}"):
            RotationModule(rep="ipdf", loss=loss, loss_kwargs=kwargs, rep_kwargs={"eval_grid": 2})
    with pytest.raises(ConfigError, match=r"rep.eval_grid must be a grid level >= 2 .*4608.*got 1"):
        build_representation("ipdf", eval_grid=1)
    with pytest.raises(ConfigError, match="rep.hidden must be a non-empty list"):
        build_representation("ipdf", hidden=[])
    with pytest.raises(ConfigError, match="rep.train_queries must be an integer >= 2"):
        build_representation("ipdf", train_queries=1)
    with pytest.raises(NotImplementedError, match="no parameter vector"):
        build_representation("ipdf", eval_grid=2).from_rotmat(torch.eye(3))


def test_temperature_search_scores_the_grid_once_and_matches_log_prob():
    """``mean_log_likelihood_at_scales`` equals the mean of log_prob at each scale, and the fitted
    temperature is the best of a brute-force sweep of scales (the objective is concave in s)."""
    rep = random_scorer()
    x = torch.randn(40, 8, generator=torch.Generator().manual_seed(7), dtype=F64)
    R = rep.sample(x, 1, generator=torch.Generator().manual_seed(8), scale=8.0)[:, 0]  # calibrated at s = 8
    at = rep.mean_log_likelihood_at_scales(x, R)
    for s in (0.5, 3.0, 20.0):
        assert at(s) == pytest.approx(mean_log_likelihood(rep, x, R, s), abs=1e-9)
    fitted = fit_temperature(rep, x, R)
    sweep = np.exp(np.linspace(math.log(0.5), math.log(100), 200))
    best = sweep[int(np.argmax([at(s) for s in sweep]))]
    assert fitted == pytest.approx(best, rel=0.03) and 3 < fitted < 25


@pytest.mark.slow
def test_normalisation_error_of_a_trained_model(cfg_factory, capsys):
    """A small ipdf trained on synthetic Wahba problems (trained with eval grid level 2): the mean test
    log-likelihood changes by at most 0.05 nats from the default evaluation grid (level 3, N = 36,864) to 8N,
    and by less than from level 2 to 3 (0.084 nats measured: level 2 is too coarse for this belief); the
    belief is far from uniform (mean log-likelihood > 1 nat), so the check is not vacuous. Prints the values
    (docs/belief.md)."""
    from rotlearn.train import train

    cfg = cfg_factory(["rep=ipdf", "loss=nll", "rep.eval_grid=2", "rep.features=64", "rep.hidden=[128]",
                       "rep.train_queries=512", "optim.lr=1e-3", "data.rotations_per_batch=32",
                       "data.matches_per_rotation=64", "data.n_test=64", "model.point_channels=[32,64,128]",
                       "model.head_channels=[64]"], epochs=40, batches=5)
    _, objects = train(cfg)
    module = objects["module"].eval()
    params, target = module.test_outputs["test"]["params"], module.test_outputs["test"]["target"]
    rep = module.rep
    with torch.no_grad():
        ll = {}
        for level in (2, 3, 4):
            rep.eval_grid = level
            ll[level] = float(rep.log_prob(params, target).double().mean())
    with capsys.disabled():
        print(f"\nipdf trained: mean test log-likelihood by grid level {ll}; N->8N {ll[3] - ll[2]:+.4f}, "
              f"8N->64N {ll[4] - ll[3]:+.4f} nats")
    assert ll[2] > 1.0
    assert abs(ll[4] - ll[3]) <= 0.05 and abs(ll[4] - ll[3]) <= abs(ll[3] - ll[2])


@pytest.mark.slow
def test_cli_train_and_eval_end_to_end(tmp_path):
    """train.py rep=ipdf loss=nll calibrate=temperature, then eval.py ood=dt calibrate=temperature on its
    checkpoint (load_rotation_module): the belief metrics are finite and eval.py reproduces train.py's
    log-likelihood and scale (a scorer not restored from the checkpoint would not)."""
    rep = ["rep=ipdf", "loss=nll", "rep.eval_grid=2", "rep.features=32", "rep.hidden=[64]", "rep.train_queries=256"]
    run = tmp_path / "train"
    proc = run_script("train.py", *rep, "calibrate=temperature", "trainer.max_epochs=1", "data.batches_per_epoch=3",
                      *TINY_SYNTHETIC, *QUIET_CLI, f"hydra.run.dir={run}", timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = json.loads((run / "metrics.json").read_text())
    for key in ("test/log_likelihood", "test/calibration_error", "test/entropy_mean", "test/calibrated/log_likelihood",
                "calibration/scale", "test/err_mean_deg"):
        assert math.isfinite(m[key]), key
    proc = run_script("eval.py", f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "ood=dt", "calibrate=temperature",
                      "plots=false", f"hydra.run.dir={tmp_path / 'eval'}", timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    e = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert e["calibration/scale"] == pytest.approx(m["calibration/scale"], rel=1e-6)
    for key in ("test/err_mean_deg", "test/log_likelihood", "test/calibrated/log_likelihood"):
        assert e[key] == pytest.approx(m[key], rel=1e-5, abs=1e-6), key
    assert any(k.startswith("test/dt/") for k in e)
    # scripts/grid_error.py on every test sample: its level-2 rows are the evaluation's log-likelihoods (level 2 is
    # the checkpoint's grid), raw and at the fitted temperature
    scale = m["calibration/scale"]
    proc = run_script("scripts/grid_error.py", f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "n=100000",
                      "levels=2,3", f"scale={scale!r}", timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [line.split("|")[1:-1] for line in proc.stdout.splitlines() if line.startswith("| 2 ") or line.startswith("| 3 ")]
    assert [(r[0].strip(), r[1].strip()) for r in rows] == [("2", "4,608"), ("3", "36,864")] * 2
    assert float(rows[0][3]) == pytest.approx(m["test/log_likelihood"], abs=1e-4)
    assert float(rows[2][3]) == pytest.approx(m["test/calibrated/log_likelihood"], abs=1e-4)
    assert float(rows[1][4]) == pytest.approx(float(rows[1][3]) - float(rows[0][3]), abs=2e-4)
    # eval.py eval_grid=3: the evaluation on the 8N grid gives grid_error.py's level-3 value (a new OOD fitting cache)
    proc = run_script("eval.py", f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}", "ood=dt", "eval_grid=3",
                      "plots=false", f"hydra.run.dir={tmp_path / 'eval3'}", timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    e3 = json.loads((tmp_path / "eval3" / "metrics.json").read_text())
    assert e3["eval_grid"] == 3 and e["eval_grid"] == 2
    assert e3["test/log_likelihood"] == pytest.approx(float(rows[1][3]), abs=1e-4)
    assert len(list((run / "eval_cache").glob("ood_fit_*.pt"))) == 2


@pytest.mark.slow
def test_cli_point_loss_refused_before_training(tmp_path):
    proc = run_script("train.py", "rep=ipdf", "rep.eval_grid=2", *QUIET_CLI, f"hydra.run.dir={tmp_path}", timeout=200)
    assert proc.returncode != 0 and "rep=ipdf trains by its likelihood alone" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "checkpoints").exists()
