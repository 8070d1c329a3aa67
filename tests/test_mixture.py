"""rep=A_mix, a mixture of Bingham beliefs of rep A, against independent oracles (scipy Haar draws,
rep A's closed forms, hand-built separated mixtures)."""
import copy
import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from conftest import compose_config
from rotlearn.losses import build_loss
from rotlearn.predictions import RotationPrediction
from rotlearn.representations import build_representation
from rotlearn.so3 import (
    angular_distance_deg,
    bingham_params,
    bingham_second_moment,
    rotmat_to_unitquat,
    theta_to_symmat,
)
from test_symmetry_metrics import tetrahedral_group, tetrahedral_quats, tight_params

F64 = torch.float64


def haar(n: int, seed: int) -> torch.Tensor:
    """(n, 3, 3) Haar rotations from scipy, float64."""
    return torch.from_numpy(Rotation.random(n, random_state=seed).as_matrix())


def moderate_mixture(k: int = 3, seed: int = 0) -> torch.Tensor:
    """(k * 11,) a mixture of moderately concentrated, overlapping components with unequal weights."""
    g = torch.Generator().manual_seed(seed)
    theta = 2.0 * torch.randn(k, 10, generator=g, dtype=F64)
    logits = torch.randn(k, 1, generator=g, dtype=F64)
    return torch.cat([theta, logits], -1).flatten()


def test_log_prob_integrates_to_one_and_entropy_over_haar():
    """E_Haar[p] = 1 and E_Haar[-p log p] = the Monte Carlo entropy, over 2e5 scipy Haar rotations, 4 SE
    (+ 4 SE of the entropy's own estimate)."""
    rep = build_representation("A_mix", k=3)
    x = moderate_mixture()
    lp = rep.log_prob(x, haar(200_000, 1))
    p = lp.exp()
    se = float(p.std()) / math.sqrt(len(p))
    assert abs(float(p.mean()) - 1.0) < 4 * se and se < 0.02
    h = -(p * lp)
    entropy, entropy_se = rep.entropy_estimate(x)
    assert abs(float(h.mean()) - float(entropy)) < 4 * (float(h.std()) / math.sqrt(len(h)) + float(entropy_se))
    assert float(entropy) < 0 and torch.equal(rep.entropy(x), entropy)  # seeded: the same value every call


def test_k1_is_rep_A():
    """k = 1: log_prob and mode equal rep A's of the first 10 parameters (the logit is irrelevant); the
    entropy is A's exact one within 4 Monte Carlo standard errors; concentration=log the same."""
    A, mix = build_representation("A"), build_representation("A_mix", k=1)
    theta = 2.0 * torch.randn(6, 10, generator=torch.Generator().manual_seed(2), dtype=F64)
    x = torch.cat([theta, torch.randn(6, 1, dtype=F64)], -1)
    R = haar(6, 2)
    assert mix.n_params == 11
    assert torch.allclose(mix.log_prob(x, R), A.log_prob(theta, R), atol=1e-12)
    assert torch.allclose(mix.mode(x), A.mode(theta), atol=1e-12)
    entropy, se = mix.entropy_estimate(x, n=2048)
    assert (entropy - A.entropy(theta)).abs().max() < 4 * se.max() and se.max() < 0.05
    assert torch.allclose(mix.dispersion(x), -A.log_prob(theta, A.mode(theta)), atol=1e-12)
    A_log, mix_log = build_representation("A", concentration="log"), build_representation("A_mix", k=1, concentration="log")
    x_log = torch.cat([x[:, :10], torch.linspace(-1, 3, 6, dtype=F64)[:, None], x[:, 10:]], -1)
    assert mix_log.n_params == 12
    assert torch.allclose(mix_log.log_prob(x_log, R), A_log.log_prob(x_log[:, :11], R), atol=1e-12)


def test_k1_samples_have_A_second_moment():
    """Draws of A_mix with k = 1 follow A's law: E[q q^T] = D diag(bingham_second_moment(Lam)) D^T, 2e4 draws, 5 SE."""
    mix = build_representation("A_mix", k=1)
    theta = 2.0 * torch.randn(10, generator=torch.Generator().manual_seed(3), dtype=F64)
    D, lam = bingham_params(theta_to_symmat(theta))
    M = D @ torch.diag(bingham_second_moment(lam)) @ D.mT
    q = rotmat_to_unitquat(mix.sample(torch.cat([theta, torch.zeros(1, dtype=F64)]), 20_000,
                                      generator=torch.Generator().manual_seed(4)))
    qq = (q[:, :, None] * q[:, None, :]).flatten(-2)
    assert ((qq.mean(0) - M.flatten()).abs() < 5 * qq.std(0) / math.sqrt(20_000) + 1e-12).all()


def test_samples_follow_the_density():
    """E[R] and the component frequencies of 2e4 draws against self-normalised importance sampling of
    2e5 scipy Haar rotations weighted by the density (independent of the sampler), 5 combined SE."""
    rep = build_representation("A_mix", k=3)
    x = moderate_mixture(seed=5)
    draws = rep.sample(x, 20_000, generator=torch.Generator().manual_seed(6))
    Rs = haar(200_000, 7)
    w = rep.log_prob(x, Rs).exp()
    w = w / w.sum()
    features = lambda R: torch.cat([R.flatten(-2), (R[..., 0, 0] > 0).to(F64)[..., None]], -1)  # noqa: E731
    f_draws, f_haar = features(draws), features(Rs)
    oracle = (w[:, None] * f_haar).sum(0)
    se_oracle = ((w[:, None] ** 2 * (f_haar - oracle) ** 2).sum(0)).sqrt()
    se_draws = f_draws.std(0) / math.sqrt(len(draws))
    assert ((f_draws.mean(0) - oracle).abs() < 5 * (se_draws + se_oracle)).all()
    assert draws.shape == (20_000, 3, 3) and torch.allclose(draws @ draws.mT, torch.eye(3, dtype=F64).expand_as(draws), atol=1e-12)


def test_mode_is_the_heaviest_separated_component():
    """Tight components at T's elements with weights softmax(logits): the mode is the heaviest one's element,
    whichever slot it sits in; from_rotmat(R) has mode R."""
    rep = build_representation("A_mix", k=12)
    G = tetrahedral_group()
    for heavy in (0, 4, 11):
        logits = torch.zeros(12, dtype=F64)
        logits[heavy] = 0.7
        x = tight_params(tetrahedral_quats(), c=50.0, logits=logits)
        assert float(angular_distance_deg(rep.mode(x), G[heavy])) < 1e-4
    R = haar(3, 8)
    assert torch.allclose(rep.mode(rep.from_rotmat(R)), R, atol=1e-9)


def test_scale_multiplies_every_component():
    """``scale``: the belief of every ``A_j`` times ``scale`` (the linear parameters times it), weights unchanged."""
    rep = build_representation("A_mix", k=4)
    x = torch.stack([moderate_mixture(4, seed) for seed in range(3)])
    s = torch.tensor([0.5, 2.0, 7.0], dtype=F64)
    blocks = x.unflatten(-1, (4, 11))
    scaled = torch.cat([blocks[..., :10] * s[:, None, None], blocks[..., 10:]], -1).flatten(-2)
    R = haar(3, 9)
    assert torch.allclose(rep.log_prob(x, R, scale=s), rep.log_prob(scaled, R), atol=1e-10)
    assert torch.allclose(rep.dispersion(x, scale=s), rep.dispersion(scaled), atol=1e-10)
    assert torch.allclose(rep.entropy(x, scale=s), rep.entropy(scaled), atol=1e-10)
    assert torch.allclose(rep.mode(x), rep.mode(scaled), atol=1e-10)
    assert bool((rep.dispersion(x, scale=10.0) < rep.dispersion(x)).all())  # more concentrated: lower
    with pytest.raises(ValueError, match="scale must be > 0"):
        rep.log_prob(x, R, scale=-s)


def test_nll_gradients_finite_and_reach_every_component():
    rep = build_representation("A_mix", k=5)
    x = torch.stack([moderate_mixture(5, seed) for seed in range(4)]).requires_grad_()
    loss = build_loss("nll")(RotationPrediction(rep, x), haar(4, 10)).sum()
    (g,) = torch.autograd.grad(loss, x)
    assert torch.isfinite(g).all() and bool((g.unflatten(-1, (5, 11)).abs().sum((0, 2)) > 0).all())


def test_options_config_and_user_errors():
    from rotlearn.module import RotationModule

    cfg = compose_config(["rep=A_mix", "rep.k=4", "loss=nll"])
    assert (cfg.rep.name, cfg.rep.k, cfg.rep.concentration, cfg.rep.entropy_samples) == ("A_mix", 4, "linear", 256)
    module = RotationModule(rep="A_mix", rep_kwargs={"k": 4}, loss="nll", model="pointnet")
    assert module.rep.n_params == 44
    with pytest.raises(ValueError, match="rep.k must be an integer >= 1, got 0"):
        build_representation("A_mix", k=0)
    with pytest.raises(ValueError, match="rep.entropy_samples must be an integer >= 2"):
        build_representation("A_mix", entropy_samples=1)
    with pytest.raises(ValueError, match="rep.concentration='exp' is not valid"):
        build_representation("A_mix", concentration="exp")
    with pytest.raises(ValueError, match="expects 44 parameters"):
        module.rep.log_prob(torch.zeros(10), torch.eye(3))


def test_uniform_belief_is_zero():
    """All-zero parameters: every component uniform, so log_prob, entropy and dispersion are 0, hdr_mass 1 (ties)."""
    rep = build_representation("A_mix", k=4)
    x = torch.zeros(44, dtype=F64)
    R = haar(5, 11)
    assert torch.allclose(rep.log_prob(x, R), torch.zeros(5, dtype=F64), atol=1e-9)
    assert float(rep.entropy(x)) == pytest.approx(0.0, abs=1e-9)
    assert float(rep.dispersion(x)) == pytest.approx(0.0, abs=1e-9)
    assert torch.all(rep.hdr_mass(x, R, generator=torch.Generator().manual_seed(0)) == 1.0)


def test_hdr_mass_against_importance_sampling():
    """P(p(X) >= p(R)) (the interface's default from draws) against self-normalised importance sampling
    of 2e5 scipy Haar rotations; bound 0.03 (4096 draws: SE <= 0.008)."""
    rep = build_representation("A_mix", k=3)
    x = moderate_mixture(seed=12)
    Rs = haar(200_000, 13)
    lp = rep.log_prob(x, Rs)
    w = (lp - lp.max()).exp()
    targets = torch.cat([rep.mode(x)[None], haar(5, 14)])
    mass = rep.hdr_mass(x, targets, n_samples=4096, generator=torch.Generator().manual_seed(15))
    oracle = torch.stack([(w * (lp >= t)).sum() / w.sum() for t in rep.log_prob(x, targets)])
    assert float(mass[0]) == pytest.approx(0.0, abs=2e-3) and torch.allclose(mass, oracle, atol=0.03)


def test_nll_adds_the_winner_takes_all_term():
    """loss=nll on A_mix: -log p(R) + wta_weight * (-log(w_j p_j(R))) of the component j nearest R by its mode,
    here built by hand from separated components; the term is >= the mixture's nll; wta_weight=0: nll alone."""
    G = tetrahedral_group()
    logits = torch.tensor([0.3, -0.2, 0.0], dtype=F64)
    x = tight_params(tetrahedral_quats()[[0, 4, 9]], c=20.0, logits=logits)[None].expand(3, -1)
    target = G[[4, 0, 9]] @ torch.from_numpy(Rotation.from_rotvec([0.1, 0.0, 0.05]).as_matrix())
    rep, plain = build_representation("A_mix", k=3), build_representation("A_mix", k=3, wta_weight=0.0)
    one = build_representation("A_mix", k=1)
    log_w = torch.log_softmax(logits, 0)
    winner = [1, 0, 2]  # the component each target sits next to
    by_hand = torch.stack([-(log_w[j] + one.log_prob(torch.cat([x[i, 11 * j: 11 * j + 10], torch.zeros(1, dtype=F64)]), target[i]))
                           for i, j in enumerate(winner)])
    nll = -rep.log_prob(x, target)
    assert torch.allclose(rep.winner_nll(x, target), by_hand, atol=1e-12) and bool((by_hand >= nll).all())
    assert torch.allclose(build_loss("nll")(RotationPrediction(rep, x), target), nll + by_hand, atol=1e-12)
    assert torch.equal(build_loss("nll")(RotationPrediction(plain, x), target), nll)
    with pytest.raises(ValueError, match="rep.wta_weight must be >= 0"):
        build_representation("A_mix", wta_weight=-1.0)


def train_on_the_group(rep, steps: int = 100, batch: int = 16, seed: int = 0) -> float:
    """A small MLP on a constant input trained with loss=nll (Adam, lr 1e-2) on targets drawn from T;
    returns the sym log-likelihood, the mean log_prob over T's 12 rotations."""
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(4, 32), torch.nn.ReLU(), torch.nn.Linear(32, rep.n_params)).double()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-2)
    loss = build_loss("nll")
    inputs = torch.ones(batch, 4, dtype=F64)
    G, g = tetrahedral_group(), torch.Generator().manual_seed(seed)
    for _ in range(steps):
        value = loss(RotationPrediction(rep, net(inputs)), G[torch.randint(0, 12, (batch,), generator=g)]).mean()
        optimizer.zero_grad()
        value.backward()
        optimizer.step()
    with torch.no_grad():
        return float(rep.log_prob(net(inputs[:1]), G).mean())


@pytest.mark.slow
def test_the_recipe_beats_a_single_A_on_a_12_element_group():
    """On T's 12 rotations a single Bingham can do no better than uniform (T's quaternions have second moment
    I/4): rep A stays at 0; A_mix (k = 12) with the winner-takes-all term reaches > 3 nats in 100 steps
    (measured 4.21, 3.4 CPU s); without it (wta_weight=0) it collapses to the uniform belief (measured -0.005)."""
    single = train_on_the_group(build_representation("A"))
    mixture = train_on_the_group(build_representation("A_mix", k=12))
    collapsed = train_on_the_group(build_representation("A_mix", k=12, wta_weight=0.0))
    assert abs(single) < 0.2 and mixture > single + 3.0 and collapsed < 1.0


def test_component_log_normalizers_against_haar_monte_carlo_and_log_normalizer_refused():
    """Each component's normaliser ``log E_Haar[exp(-q^T A_j q)]`` against 2e5 scipy Haar rotations (4 SE of
    the log-mean-exp, also at scale 2); ``log_normalizer`` refuses, naming the per-component method."""
    rep = build_representation("A_mix", k=3)
    x = moderate_mixture()
    q = torch.from_numpy(Rotation.random(200_000, random_state=3).as_quat())  # xyzw
    for scale in (1.0, 2.0):
        A, _ = rep.component_matrices(x, scale)
        exponent = -torch.einsum("ni,kij,nj->kn", q, A, q)  # (k, n)
        shift = exponent.max(-1, keepdim=True).values
        w = (exponent - shift).exp()
        mc = w.mean(-1).log() + shift.squeeze(-1)
        se = w.std(-1) / math.sqrt(w.shape[-1]) / w.mean(-1)  # the SE of the log, to first order
        exact = rep.component_log_normalizers(x, scale)
        assert exact.shape == (3,) and bool(((exact - mc).abs() < 4 * se).all()) and float(se.max()) < 0.05
    with pytest.raises(TypeError, match=r"one normaliser per component.*component_log_normalizers\(x\)"):
        rep.log_normalizer(x)


def test_reused_normalisers_change_no_value_or_gradient():
    """The kept normalisers of the last input (module docstring, "Cost") against a fresh representation per
    call: a training step's loss then mode, an evaluation's no-grad calls, a gradient after a no-grad call
    on the same tensor, two backward passes on one tensor, an in-place change of the input, a new scale."""
    kept = build_representation("A_mix", k=4)

    def fresh(method, *args, **kwargs):
        return getattr(build_representation("A_mix", k=4), method)(*args, **kwargs)

    x = torch.stack([moderate_mixture(4, seed) for seed in range(3)]).requires_grad_()
    R = haar(3, 11)
    nll = build_loss("nll")
    loss = nll(RotationPrediction(kept, x), R).sum()  # the training step: the loss, then the mode
    assert torch.equal(kept.to_rotmat(x), fresh("to_rotmat", x))
    copy.deepcopy(kept)  # the kept normalisers hold no graph (an EMA copy of the module deep-copies the rep)
    (g,) = torch.autograd.grad(loss, x)
    (g_fresh,) = torch.autograd.grad(nll(RotationPrediction(build_representation("A_mix", k=4), x), R).sum(), x)
    assert torch.equal(g, g_fresh)
    with torch.no_grad():  # an evaluation: log-likelihood, dispersion, entropy of one batch
        y = x.detach().clone()
        for method, args in (("log_prob", (y, R)), ("dispersion", (y,)), ("entropy", (y,))):
            assert torch.equal(getattr(kept, method)(*args), fresh(method, *args))
    z = x.detach().clone()
    kept.log_prob(z, R).sum()  # no gradient: kept without a graph
    z.requires_grad_()
    for _ in range(2):  # a gradient after it, twice on one tensor: each call has its own graph
        (gz,) = torch.autograd.grad(kept.log_prob(z, R).sum(), z)
        (gz_fresh,) = torch.autograd.grad(fresh("log_prob", z, R).sum(), z)
        assert torch.equal(gz, gz_fresh) and bool(gz.abs().sum() > 0)
    with torch.no_grad():
        y = x.detach().clone()
        kept.log_prob(y, R)
        y[:, 0] += 1.0  # in place: a new version, new normalisers
        assert torch.equal(kept.log_prob(y, R), fresh("log_prob", y, R))
        assert torch.equal(kept.log_prob(y, R, scale=0.5), fresh("log_prob", y, R, scale=0.5))
