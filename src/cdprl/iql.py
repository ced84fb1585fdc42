"""Implicit Q-Learning (Kostrikov, Nair, Levine 2021) for the CDPR compensation policy, in one readable file.

Losses (IQL paper eq. 5, 6, 7; u = Q̄(s, a) − V(s), Q̄ = min of the two target critics):

    L_V(ψ) = E[ L2_τ(Q̄(s, a) − V_ψ(s)) ],        L2_τ(u) = |τ − 1(u < 0)| · u²         (expectile_loss)
    L_Q(θ) = Σ_i E[ (r + γ (1 − d) V_ψ(s') − Q_θi(s, a))² ]   (q_loss; time-outs bootstrap: d = terminal only)
    L_π(φ) = −E[ w(A) · log π_φ(a | s) ],  A = Q̄ − V,  w = min(exp(β·A), 100)  (awr_loss, advantage_weights)

``beta_convention``: "inverse_temperature" weights exp(β·A) (IQL paper / JAX code, default);
"temperature" weights exp(A / β) (rlkit, most likely the CDPR paper's code).
``update_order``: "jax" — V step, then actor with the new V, then Q with the new V, then Polyak
(ikostrikov/implicit_q_learning ``_update_jit``); "rlkit" — every loss from the pre-update parameters.
The paper's table (Chen et al., Table 1 and §4.1) is in :data:`PRESETS`.

Rewards in a batch are the training rewards (see :func:`resolve_reward_transform`); observations in a batch
are already normalised with ``(obs − obs_mean) / obs_std`` (the training loop normalises the dataset once).
No method here reads or writes files and :meth:`IQL.update` never synchronises with the host.

Device (``IQLConfig.device``: "cpu", "cuda" or "cuda:N", :func:`training_device`). The networks are drawn on
the CPU from the seeded CPU generator and then moved, so a seed gives the same initial weights on every
device; every parameter, Adam moment and step counter, the column indices and the normalisation vectors
live on the device, and so must a batch. On the CPU the bits are those of a build without this setting.
On CUDA a run is repeatable only as far as its kernels are (``torch.use_deterministic_algorithms`` with
cuBLAS's fixed workspace, set by :mod:`cdprl.training`): the same GPU model, driver and torch build give
the same bits; another GPU, or the CPU, gives other rounding, not other samples.

The statement of the algorithm is :mod:`cdprl.iql_reference` (autograd, ``torch.optim.Adam``);
:meth:`IQL.update` is its fast path: it builds no autograd graph. The loss values and their weights are the
shared functions below and only the gradients are written out: the forward passes keep each layer's input,
the backward passes and the three loss gradients are hand-written (tests/test_iql.py checks them against
autograd, tests/test_iql_reference.py a whole step against the reference), and Adam runs as
``torch._fused_adam_`` on the optimizers' own state (:func:`adam_step`). The modules' ``forward`` are the
same passes and stay differentiable (evaluation, the reference, policy export).
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from cdprl.errors import CdprlError
from cdprl.features import FEATURES

BETA_CONVENTIONS = ("inverse_temperature", "temperature")
EXTRACTIONS = ("awr", "ddpg_bc")
UPDATE_ORDERS = ("jax", "rlkit")
DEVICE_TYPES = ("cpu", "cuda")
CUDA_REQUIREMENTS = "envs/requirements-cuda.txt"
GEMM_PRECISIONS = ("fp32", "bf16x3")


@dataclass
class IQLConfig:
    """Every IQL hyperparameter with its default (defaults = the paper's Table 1 experiment values)."""

    # networks: 2 x 256 ReLU MLPs for the policy, the two Q (+ targets) and V (Table 1)
    hidden: tuple[int, ...] = (256, 256)
    # the policy's hidden widths when they differ from the critics' (None: ``hidden``); () is a policy
    # linear in its inputs (with the gain head: a gain affine in the state, tanh-bounded)
    actor_hidden: tuple[int, ...] | None = None
    log_std_min: float = -5.0  # state-independent log-std of the Gaussian policy, clamped to [min, max]
    log_std_max: float = 2.0
    # IQL
    discount: float = 0.99  # γ
    expectile: float = 0.85  # τ ("quantile" in Table 1)
    beta: float = 5.0  # β
    beta_convention: str = "inverse_temperature"  # or "temperature" (rlkit): weight exp(A / β)
    exp_adv_clip: float = 100.0  # w = exp(min(x, log 100))
    # policy extraction from the critics: "awr" (IQL paper eq. 7: the paper's, the default), or "ddpg_bc":
    # maximise Q̄ with a behaviour-cloning term (DDPG+BC, compared with AWR in Park et al. 2024, "Is Value
    # Learning Really the Main Bottleneck in Offline RL?"), L_π = −E[Q̄(s, μ)] / E|Q̄(s, μ) − V(s)| +
    # bc_alpha E‖μ − a‖²: its fixed point is not the behaviour-weighted mean AWR shrinks towards. The Q
    # term is scaled by the advantage's magnitude, not TD3+BC's E|Q̄|: the same gradient direction, but
    # unchanged by a reward offset (the experiment's 0.04 r + 2.8 puts E|Q̄| ~ 280, A ~ 0.1)
    policy_extraction: str = "awr"
    bc_alpha: float = 0.4  # ddpg_bc's behaviour-cloning weight beside the normalised Q term
    update_order: str = "jax"  # or "rlkit"
    policy_update_period: int = 1  # policy parameters change on steps n ≡ 0 (mod period)
    target_tau: float = 0.005  # Polyak rate α: target ← (1 − α) target + α Q (paper silent; JAX/CORL value)
    # optimisation (Adam); value_lr is used for both Q networks and V, as in rlkit's qf_lr
    policy_lr: float = 3e-5
    value_lr: float = 1e-5
    batch_size: int = 512
    epochs: int = 300
    steps_per_epoch: int = 600
    # observation features the policy does not see (indices into the dataset's observation vector); the
    # critics always see the whole state. The cdprl configs drop the "action to be performed" (state part 5,
    # columns 27-29): fed back through it, a policy copies its previous action and drifts
    # (docs/deviations.md).
    actor_exclude_obs: tuple[int, ...] = ()
    # the same for the critics (Q1, Q2, V): columns they do not see (default: they see everything)
    critic_exclude_obs: tuple[int, ...] = ()
    # derived features appended to the observation before normalisation (cdprl.features, e.g. "enc_delta");
    # actor_exclude_obs / critic_exclude_obs index into the extended vector
    obs_features: tuple[str, ...] = ()
    # gain head (a design beyond the paper, docs/design.md §3.10): with a derived feature u of act_dim columns
    # named here (e.g. "xyz_delta", the commanded displacement over the last cycle [m]), the policy's mean
    # is actor_gain_max tanh(f(s)) ⊙ u / action bound: a per-axis gain on the motion, so the compensation
    # is proportional to the motion and zero at rest, as eq. (15)'s act_j = m_j dx_j is
    actor_gain: str | None = None
    actor_gain_max: float = 0.05  # bound of the gain |g_j| (dimensionless; eq. 15's m_j is on m_range)
    # data
    normalize_observations: bool = True  # mean/std of the dataset observations, std + eps (1 if std < eps)
    obs_norm_eps: float = 1e-3
    reward_scale: float = 1.0  # applied at training time on top of the stored rewards: r' = scale r + shift
    reward_shift: float = 0.0
    # Total transform the networks must see, relative to the raw eq. (10) reward; None = no target. The
    # training part is derived from the dataset's recorded data-stage transform, so it is never applied twice.
    reward_transform: tuple[float, float] | None = None
    # runtime
    # the update's GEMMs (IQL.update; evaluation and the exported policy are fp32): "fp32", or "bf16x3",
    # each operand split x = hi + lo in bf16 and x·y ≈ hi·hi + hi·lo + lo·hi accumulated in fp32
    # (bf16x3_baddbmm). Off by default: on a CPU without bf16 units it is slower (`cdprl bench iql`)
    gemm_precision: str = "fp32"
    seed: int = 0
    threads: int = 1  # torch.set_num_threads during training
    device: str = "cpu"  # torch device of the update: "cpu", "cuda" or "cuda:N" (training_device)
    eval_batch_size: int = 2048  # fixed batch of dataset (s, a) for the logged mean Q1, Q2, V (Fig. 9)
    preset: str = "custom"

    def validate(self) -> None:
        """Raise CdprlError naming the first bad field."""

        def bad(name: str, why: str) -> CdprlError:
            return CdprlError(f"IQLConfig.{name} = {getattr(self, name)!r}: {why}")

        if self.beta_convention not in BETA_CONVENTIONS:
            raise bad("beta_convention", f"must be one of {BETA_CONVENTIONS}")
        if self.update_order not in UPDATE_ORDERS:
            raise bad("update_order", f"must be one of {UPDATE_ORDERS}")
        if self.gemm_precision not in GEMM_PRECISIONS:
            raise bad("gemm_precision", f"must be one of {GEMM_PRECISIONS}")
        for name in ("policy_update_period", "batch_size", "epochs", "steps_per_epoch", "threads"):
            if int(getattr(self, name)) < 1:
                raise bad(name, "must be >= 1")
        if int(self.eval_batch_size) < 1:
            raise bad("eval_batch_size", "must be >= 1")
        for name in ("log_std_min", "log_std_max"):
            if not math.isfinite(getattr(self, name)):
                raise bad(name, "must be finite")
        if self.log_std_min > self.log_std_max:
            raise bad("log_std_min", f"must not exceed log_std_max = {self.log_std_max!r}")
        if not 0 < self.expectile < 1:
            raise bad("expectile", "must be in (0, 1)")
        if not 0 <= self.target_tau <= 1:
            raise bad("target_tau", "must be in [0, 1]")
        if not 0 <= self.discount <= 1:
            raise bad("discount", "must be in [0, 1]")
        for name in ("beta", "exp_adv_clip", "policy_lr", "value_lr", "obs_norm_eps", "actor_gain_max"):
            if not getattr(self, name) > 0:
                raise bad(name, "must be > 0")
        if not self.hidden or min(self.hidden) < 1:
            raise bad("hidden", "must be a non-empty tuple of positive widths")
        if self.actor_hidden is not None and any(int(h) < 1 for h in self.actor_hidden):
            raise bad("actor_hidden", "must be a tuple of positive widths (empty: a linear policy)")
        for name in ("actor_exclude_obs", "critic_exclude_obs"):
            if any(int(i) < 0 for i in getattr(self, name)):
                raise bad(name, "indices must be >= 0")
        unknown = [n for n in self.obs_features if n not in FEATURES]
        if unknown:
            raise bad("obs_features", f"unknown feature '{unknown[0]}' (choose from {sorted(FEATURES)})")
        if self.actor_gain is not None and self.actor_gain not in self.obs_features:
            raise bad("actor_gain", f"must be one of obs_features {list(self.obs_features)}")
        if self.policy_extraction not in EXTRACTIONS:
            raise bad("policy_extraction", f"must be one of {list(EXTRACTIONS)}")
        if not self.bc_alpha >= 0:
            raise bad("bc_alpha", "must be >= 0")
        if self.reward_transform is not None and len(self.reward_transform) != 2:
            raise bad("reward_transform", "must be (scale, shift) or None")
        training_device(self.device)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# Chen et al.: simulation (§4.1 text) and experiment (Table 1). Both: 2x256 ReLU, batch 512, 300 x 600 steps,
# γ 0.99, β 5.0, τ 0.85. The policy-update delay of 3 is stated for the simulation only. The experiment
# reward transform 0.04x + 2.8 is normally applied by the data stage and recorded in the dataset; training
# then applies the identity (resolve_reward_transform). The simulation data stage maps rewards to [0, 1].
PRESETS: dict[str, dict[str, Any]] = {
    "sim": dict(policy_lr=1e-5, value_lr=2e-5, policy_update_period=3, reward_transform=None),
    "experiment": dict(policy_lr=3e-5, value_lr=1e-5, policy_update_period=1, reward_transform=(0.04, 2.8)),
}


def config_change(
    old: dict[str, Any], new: dict[str, Any], skip: tuple[str, ...] = ()
) -> tuple[str, Any, Any] | None:
    """The first IQLConfig field (not in ``skip``) whose value differs between two ``to_dict()`` records,
    as (name, old, new); None when they agree (tuples and JSON lists compare equal). A field a record
    lacks (written before the field existed) has its default, which keeps the earlier behaviour."""

    def plain(v: Any) -> Any:
        return list(v) if isinstance(v, list | tuple) else v

    defaults = IQLConfig().to_dict()
    for f in dataclasses.fields(IQLConfig):
        a, b = old.get(f.name, defaults[f.name]), new.get(f.name, defaults[f.name])
        if f.name not in skip and plain(a) != plain(b):
            return f.name, a, b
    return None


def preset(name: str, **overrides: Any) -> IQLConfig:
    """IQLConfig of a named preset ("sim" or "experiment") with field overrides."""
    if name not in PRESETS:
        raise CdprlError(f"unknown IQL preset '{name}' (choose from {sorted(PRESETS)})")
    fields = {f.name for f in dataclasses.fields(IQLConfig)}
    for k in overrides:
        if k not in fields:
            raise CdprlError(f"unknown IQLConfig field '{k}'")
    cfg = IQLConfig(**{**PRESETS[name], "preset": name, **overrides})
    cfg.validate()
    return cfg


def resolve_reward_transform(config: IQLConfig, data_stage: tuple[float, float]) -> tuple[float, float]:
    """(scale, shift) training applies to the stored rewards, given the data stage's recorded transform.

    With ``config.reward_transform = (s, b)`` (wanted r_train = s r_raw + b) and the data stage's
    r_stored = s_d r_raw + b_d: r_train = (s / s_d) r_stored + (b − s b_d / s_d); identity if already applied.
    Without it, training applies (reward_scale, reward_shift), refused if the data stage already transformed.
    """
    s_d, b_d = (float(x) for x in data_stage)
    identity_data = (s_d, b_d) == (1.0, 0.0)
    identity_train = (config.reward_scale, config.reward_shift) == (1.0, 0.0)
    if config.reward_transform is not None:
        if not identity_train:
            raise CdprlError(
                "IQLConfig: set either reward_transform (total) or reward_scale/reward_shift, not both"
            )
        s, b = (float(x) for x in config.reward_transform)
        return s / s_d, b - s * b_d / s_d
    if not identity_data and not identity_train:
        raise CdprlError(
            f"dataset rewards were already transformed by the data stage (scale {s_d}, shift {b_d}); "
            f"reward_scale/reward_shift ({config.reward_scale}, {config.reward_shift}) would transform them "
            "twice: set reward_transform=SCALE,SHIFT (the wanted total) instead"
        )
    return float(config.reward_scale), float(config.reward_shift)


def training_device(spec: str, key: str = "IQLConfig.device") -> torch.device:
    """The torch.device a device setting names: "cpu", "cuda" (the current GPU) or "cuda:N".

    A one-line CdprlError naming ``key`` for any other string, for CUDA on a torch build without it or on
    a machine where torch sees no GPU, and for an index past the last GPU; never a fallback to the CPU.
    The CPU is ``torch.device("cpu")`` and "cuda" resolves to its index, so the result equals the
    ``.device`` of the tensors placed on it.
    """
    try:
        dev = torch.device(spec) if isinstance(spec, str) else None
    except (RuntimeError, TypeError, ValueError):
        dev = None
    if dev is None or dev.type not in DEVICE_TYPES or (dev.type == "cpu" and dev.index not in (None, 0)):
        raise CdprlError(f"{key} = {spec!r}: unknown device (choose cpu, cuda or cuda:N)")
    if dev.type == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        if torch.version.cuda is None:
            why = f"this torch build has no CUDA (torch {torch.__version__}); install {CUDA_REQUIREMENTS}"
        else:
            why = f"torch {torch.__version__} sees no CUDA GPU (driver, CUDA_VISIBLE_DEVICES)"
        raise CdprlError(f"{key} = {spec!r}: CUDA requested but {why}")
    n = torch.cuda.device_count()
    if dev.index is not None and dev.index >= n:
        raise CdprlError(f"{key} = {spec!r}: this machine has {n} CUDA device(s), cuda:0 to cuda:{n - 1}")
    return torch.device("cuda", torch.cuda.current_device() if dev.index is None else dev.index)


# ------------------------------------------------------------------------------------- pure helpers


def input_columns(
    obs_dim: int, exclude: tuple[int, ...], key: str = "actor_exclude_obs", allow_empty: bool = False
) -> list[int]:
    """Observation columns a network reads: ``range(obs_dim)`` but ``exclude`` (CdprlError naming the
    IQLConfig field ``key`` if an index is outside, or nothing is left unless ``allow_empty``)."""
    bad = sorted(int(i) for i in exclude if not 0 <= int(i) < obs_dim)
    if bad:
        raise CdprlError(f"IQLConfig.{key}: index {bad[0]} outside the observation (size {obs_dim})")
    cols = [i for i in range(obs_dim) if i not in {int(j) for j in exclude}]
    if not cols and not allow_empty:
        raise CdprlError(f"IQLConfig.{key}: excludes every observation feature")
    return cols


def expectile_weights(u: Tensor, tau: float) -> Tensor:
    """The expectile loss's weights |τ − 1(u < 0)|, elementwise."""
    return torch.where(u < 0, 1.0 - tau, tau)


def expectile_loss(u: Tensor, tau: float, weights: Tensor | None = None) -> Tensor:
    """Mean asymmetric squared loss L2_τ(u) = |τ − 1(u < 0)| u² (IQL eq. 5); minimiser = τ-expectile.
    ``weights``: :func:`expectile_weights` of ``u`` if already computed."""
    w = expectile_weights(u, tau) if weights is None else weights
    return (w * u.square()).mean()


def q_loss(q: Tensor, y: Tensor) -> Tensor:
    """TD loss Σ_i mean_B (Q_i − y)² of the critics' values q (E, B) against the targets y (B,)."""
    return (q - y).square().mean(dim=1).sum()


def gaussian_log_prob(act: Tensor, mean: Tensor, log_std: Tensor) -> tuple[Tensor, Tensor]:
    """log N(act; mean, diag(exp(log_std)²)) summed over action dimensions (B,), and the standardised
    action z = (act − mean) / σ (B, a)."""
    z = (act - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1), z


def awr_loss(log_prob: Tensor, weights: Tensor) -> Tensor:
    """Advantage-weighted regression loss −mean(w log π(a|s)) (IQL eq. 7; weights held fixed)."""
    return -(weights * log_prob).mean()


def advantage_weights(adv: Tensor, beta: float, convention: str, clip: float) -> Tensor:
    """AWR weights w = exp(min(x, log clip)), x = β·A (inverse_temperature) or A/β (temperature); ≤ clip."""
    x = adv * beta if convention == "inverse_temperature" else adv / beta
    return torch.exp(torch.clamp(x, max=math.log(clip)))


@torch.no_grad()
def soft_update(target: list[Tensor], source: list[Tensor], tau: float) -> None:
    """Polyak averaging target ← target + τ (source − target); τ = 1 copies, τ = 0 leaves it unchanged."""
    torch._foreach_lerp_(target, source, tau)


def _init_uniform_(t: Tensor, fan_in: int, gen: torch.Generator) -> None:
    # PyTorch's default Linear init range, drawn from our own generator (0 for a layer without inputs)
    bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
    with torch.no_grad():
        t.uniform_(-bound, bound, generator=gen)


# ------------------------------------------------------------------------------------------ networks
#
# Every network is a stack of E >= 1 independent members (E = 2 for the twin critics, 1 otherwise) seen by the
# training code as layers (W (E, in, out), b (E, 1, out)): detached views that share the parameters' storage
# (nn.Linear keeps its (out, in) weight for the checkpoints and the policy export). The passes are written out
# by hand (no autograd graph): one baddbmm per layer forward, two bmm per layer backward, gradients straight
# into Adam. Everything is float32; with ``gemm_precision`` "bf16x3" the GEMMs of the update are
# :func:`bf16x3_baddbmm` (inputs, outputs and everything else still float32).

Layers = list[tuple[Tensor, Tensor]]
_MATMUL = torch.backends.mkldnn.matmul


def split_bf16(x: Tensor) -> tuple[Tensor, Tensor]:
    """x = hi + lo + r: hi = bf16(x), lo = bf16(x − hi), |r| ≤ 2⁻¹⁶ |x|; both as float32 (exactly)."""
    hi = x.to(torch.bfloat16).float()
    return hi, (x - hi).to(torch.bfloat16).float()


def bf16x3_baddbmm(c: Tensor | None, a: Tensor, b: Tensor) -> Tensor:
    """c + a @ b (batched; c None: a @ b) in split bf16: a = a_hi + a_lo, b = b_hi + b_lo (bf16 values) and
    a @ b ≈ a_hi @ b_hi + a_hi @ b_lo + a_lo @ b_hi, each product of bf16 values exact in fp32 and accumulated
    in fp32; the dropped a_lo @ b_lo and the splits leave a relative error of ~2⁻¹⁶ (fp32: 2⁻²⁴, bf16: 2⁻⁸).

    The three GEMMs run in oneDNN's bf16 math mode (fp32 in and out, products on bf16 units: AMX /
    avx512_bf16, exact here since the operands are bf16 values); that is the machine this method is for.
    On a CPU without bf16 units PyTorch runs the same GEMMs on fp32 units — the same numbers (the products
    are exact either way) at three times the cost: ``cdprl bench iql`` measures it and keeps fp32 there.
    """
    a_hi, a_lo = split_bf16(a)
    b_hi, b_lo = split_bf16(b)
    prev = _MATMUL.fp32_precision
    _MATMUL.fp32_precision = "bf16"
    try:
        out = torch.bmm(a_lo, b_hi)  # the small terms first
        out.baddbmm_(a_hi, b_lo).baddbmm_(a_hi, b_hi)
    finally:
        _MATMUL.fp32_precision = prev
    return out if c is None else out.add_(c)


def _mm(c: Tensor | None, a: Tensor, b: Tensor, precision: str) -> Tensor:
    """c + a @ b (batched; c None: a @ b) at ``precision`` (IQLConfig.gemm_precision)."""
    if precision == "bf16x3":
        return bf16x3_baddbmm(c, a, b)
    return torch.bmm(a, b) if c is None else torch.baddbmm(c, a, b)


def _forward(layers: Layers, x: Tensor, cache: list | None = None, precision: str = "fp32") -> Tensor:
    """Members' outputs (E, B, out) for an input (B, in) shared by all, or one (E, B, in) of each member's
    own (:mod:`cdprl.stacked`); ``cache`` collects layer inputs."""
    n = len(layers)
    h = x if x.dim() == 3 else x.unsqueeze(0).expand(layers[0][0].shape[0], -1, -1)
    for i, (w, b) in enumerate(layers):
        if cache is not None:
            cache.append(h)
        z = _mm(b, h, w, precision)
        if i == n - 1:
            return z
        h = torch.relu(z)
    raise AssertionError("unreachable")


def _backward(
    layers: Layers, cache: list, dz: Tensor, precision: str = "fp32"
) -> list[tuple[Tensor, Tensor]]:
    """(dW (E, in, out), db (E, 1, out)) per layer from dL/d(output) (E, B, out) and the forward's cache."""
    n = len(cache)
    grads = []
    for i in range(n - 1, -1, -1):
        grads.append((_mm(None, cache[i].transpose(1, 2), dz, precision), dz.sum(1, keepdim=True)))
        if i > 0:  # ReLU backward: the layer input is relu(z), > 0 exactly where z > 0
            dh = _mm(None, dz, layers[i][0].transpose(1, 2), precision)
            dz = torch.ops.aten.threshold_backward(dh, cache[i], 0.0)
    return grads[::-1]


class MLP(nn.Module):
    """Linear–ReLU–…–Linear. Input (B, in) → output (B, out)."""

    def __init__(self, sizes: list[int], gen: torch.Generator) -> None:
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))
        for layer in self.layers:
            _init_uniform_(layer.weight, layer.in_features, gen)
            _init_uniform_(layer.bias, layer.in_features, gen)

    def views(self, detach: bool = True) -> Layers:
        """Layers as (W (1, in, out), b (1, 1, out)) views of the parameters; detached: no autograd."""
        ps = [(m.weight, m.bias) for m in self.layers]
        ps = [(w.detach(), b.detach()) for w, b in ps] if detach else ps
        return [(w.t().unsqueeze(0), b.view(1, 1, -1)) for w, b in ps]

    def grads(self, g: list[tuple[Tensor, Tensor]]) -> list[Tensor]:
        """Per-parameter gradients (parameters() order) from :func:`_backward`'s layer gradients."""
        return [t for dw, db in g for t in (dw[0].t().contiguous(), db.view(-1))]

    def forward(self, x: Tensor) -> Tensor:
        return _forward(self.views(detach=False), x)[0]


class GaussianPolicy(nn.Module):
    """π(a|s) = N(μ(s), diag(σ²)), μ = tanh(f(s)) (or tanh(f(s)) ⊙ u with a gain input u,
    IQLConfig.actor_gain), log σ a free vector clamped to [min, max] (no tanh Jacobian).

    ``forward`` returns the mean action μ, the evaluation action (paper §3.4).
    """

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator, log_std_range
    ) -> None:
        super().__init__()
        self.net = MLP([obs_dim, *hidden, act_dim], gen)
        self.log_std = nn.Parameter(torch.zeros(act_dim))
        self.log_std_min, self.log_std_max = (float(x) for x in log_std_range)

    def forward(self, obs: Tensor, gain: Tensor | None = None) -> Tensor:
        """μ for network inputs (B, n_in); ``gain`` (B, act_dim): the gain head's u (IQL.actor_gain_input)."""
        t = torch.tanh(self.net(obs))
        return t if gain is None else t * gain

    def log_prob(self, obs: Tensor, act: Tensor, gain: Tensor | None = None) -> Tensor:
        """log π(a|s) summed over action dimensions, shape (B,)."""
        log_std = self.log_std.clamp(self.log_std_min, self.log_std_max)
        return gaussian_log_prob(act, self(obs, gain).float(), log_std)[0]


class EnsembleLinear(nn.Module):
    """E independent linear layers in one batched matmul: (E, B, in) → (E, B, out) via torch.baddbmm."""

    def __init__(self, n: int, in_f: int, out_f: int, gen: torch.Generator) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, in_f, out_f))
        self.bias = nn.Parameter(torch.empty(n, 1, out_f))
        _init_uniform_(self.weight, in_f, gen)
        _init_uniform_(self.bias, in_f, gen)

    def forward(self, x: Tensor) -> Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class TwinQ(nn.Module):
    """Both critics Q_1, Q_2 as one ensemble; forward(obs (B, o), act (B, a)) → (2, B)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator, n: int = 2):
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.n = n
        self.layers = nn.ModuleList(EnsembleLinear(n, a, b, gen) for a, b in itertools.pairwise(sizes))

    def views(self, detach: bool = True) -> Layers:
        return [(m.weight.detach(), m.bias.detach()) if detach else (m.weight, m.bias) for m in self.layers]

    def grads(self, g: list[tuple[Tensor, Tensor]]) -> list[Tensor]:
        return [t for pair in g for t in pair]

    def forward(self, obs: Tensor, act: Tensor) -> Tensor:
        x = torch.cat([obs, act], dim=-1)
        return _forward(self.views(detach=False), x).squeeze(-1)


class ValueFunction(nn.Module):
    """V(s): forward(obs (B, o)) → (B,)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], gen: torch.Generator) -> None:
        super().__init__()
        self.net = MLP([obs_dim, *hidden, 1], gen)

    def forward(self, obs: Tensor) -> Tensor:
        return self.net(obs).squeeze(-1)


class Batch(NamedTuple):
    """A minibatch: obs (B, o) normalised, act (B, a) in [−1, 1], rew (B,), mask = 1 − terminal, next_obs."""

    obs: Tensor
    act: Tensor
    rew: Tensor
    mask: Tensor
    next_obs: Tensor


@torch.no_grad()
def adam_step(opt: torch.optim.Adam, grads: list[Tensor]) -> None:
    """``opt.step()`` with ``grads`` for its parameters (one group), without its Python overhead.

    The same kernel and state as ``torch.optim.Adam(fused=True).step()`` (so checkpoints are unchanged):
    state steps incremented, then ``torch._fused_adam_``.
    """
    group = opt.param_groups[0]
    params = group["params"]
    states = [opt.state[p] for p in params]
    if not states[0]:
        for p, s in zip(params, states, strict=True):  # fused Adam keeps its step on the parameter's device
            s["step"] = torch.zeros((), dtype=torch.float32, device=p.device)
            s["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            s["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
    steps = [s["step"] for s in states]
    torch._foreach_add_(steps, 1)
    beta1, beta2 = group["betas"]
    torch._fused_adam_(
        params,
        grads,
        [s["exp_avg"] for s in states],
        [s["exp_avg_sq"] for s in states],
        [],
        steps,
        amsgrad=False,
        lr=group["lr"],
        beta1=beta1,
        beta2=beta2,
        weight_decay=group["weight_decay"],
        eps=group["eps"],
        maximize=False,
        grad_scale=None,
        found_inf=None,
    )


# ------------------------------------------------------------------------------------------ algorithm


@dataclass(frozen=True)
class ActorGain:
    """Where the gain head's u comes from: u = s[:, columns] / action_scale_m, s the raw (extended)
    observation, so u is the feature in action bounds (IQLConfig.actor_gain)."""

    columns: tuple[int, ...]  # act_dim columns of the extended observation
    action_scale_m: float  # the action bound [m]


class IQL:
    """The three IQL updates on a GaussianPolicy, a TwinQ (+ frozen target copy) and a ValueFunction.

    ``gain``: the gain head's input, required exactly when ``config.actor_gain`` is set. Everything lives
    on ``self.device`` (``config.device``); :meth:`update` wants the batch there too.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: IQLConfig,
        obs_mean: Tensor | None = None,
        obs_std=None,
        gain: ActorGain | None = None,
    ) -> None:
        config.validate()
        if (gain is None) != (config.actor_gain is None):
            raise CdprlError(f"IQL: actor_gain {config.actor_gain!r} needs its ActorGain (got {gain!r})")
        if gain is not None and (len(gain.columns) != act_dim or not gain.action_scale_m > 0):
            raise CdprlError(f"IQL: {gain} must name {act_dim} columns and a positive action scale")
        self.gain = gain
        self.device = dev = training_device(config.device)
        self._gain_idx = None if gain is None else torch.tensor(gain.columns, dtype=torch.long, device=dev)
        self.config, self.obs_dim, self.act_dim = config, obs_dim, act_dim
        gen = torch.Generator().manual_seed(config.seed)  # on the CPU: the same weights on every device
        h = tuple(config.hidden)
        # a gain head may read nothing: a constant per-axis gain (eq. 15's m, chosen by IQL)
        self.actor_columns = input_columns(obs_dim, config.actor_exclude_obs, allow_empty=gain is not None)
        self._actor_idx = torch.tensor(self.actor_columns, dtype=torch.long, device=dev)
        self.critic_columns = input_columns(obs_dim, config.critic_exclude_obs, "critic_exclude_obs")
        self._critic_idx = torch.tensor(self.critic_columns, dtype=torch.long, device=dev)
        n_in, n_c = len(self.actor_columns), len(self.critic_columns)
        h_pi = h if config.actor_hidden is None else tuple(config.actor_hidden)
        log_std_range = (config.log_std_min, config.log_std_max)
        self.actor = GaussianPolicy(n_in, act_dim, h_pi, gen, log_std_range).to(dev)
        self.q = TwinQ(n_c, act_dim, h, gen).to(dev)
        self.v = ValueFunction(n_c, h, gen).to(dev)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.obs_mean = torch.zeros(obs_dim) if obs_mean is None else obs_mean.float().clone()
        self.obs_std = torch.ones(obs_dim) if obs_std is None else obs_std.float().clone()
        self.obs_mean, self.obs_std = self.obs_mean.to(dev), self.obs_std.to(dev)
        adam = dict(fused=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.policy_lr, **adam)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=config.value_lr, **adam)
        self.v_opt = torch.optim.Adam(self.v.parameters(), lr=config.value_lr, **adam)
        self._q_params = list(self.q.parameters())
        self._qt_params = list(self.q_target.parameters())
        # detached views of the parameters (they follow in-place updates and load_state_dict)
        self._views = {"actor": self.actor.net.views(), "q": self.q.views(), "v": self.v.net.views()}
        self._views["q_target"] = self.q_target.views()
        self.step = 0  # gradient steps done (host-side counter: no sync)
        self._prec = config.gemm_precision

    def _v(self, obs: Tensor, cache: list | None = None) -> Tensor:
        return _forward(self._views["v"], obs, cache, self._prec)[0, :, 0]

    def actor_gain_input(self, obs: Tensor) -> Tensor | None:
        """The gain head's g_max u (B, act_dim) for normalised observations (B, obs_dim); None without one."""
        if self.gain is None:
            return None
        idx = self._gain_idx
        raw = obs.index_select(1, idx) * self.obs_std[idx] + self.obs_mean[idx]
        return raw * (self.config.actor_gain_max / self.gain.action_scale_m)

    # --- the three losses (the shared loss functions; hand-written gradients) --------------------------
    @torch.no_grad()
    def _update_v(self, obs: Tensor, q_target: Tensor) -> tuple[Tensor, Tensor]:
        """One Adam step on L_V = E[L2_τ(Q̄ − V(s))]; returns (loss, V(s) before the step), both detached."""
        tau = self.config.expectile
        cache: list = []
        v = self._v(obs, cache)
        u = q_target.detach() - v
        weight = expectile_weights(u, tau)
        loss = expectile_loss(u, tau, weight)
        dv = weight.mul_(u).mul_(-2.0 / u.shape[0])  # dL/dV
        dv = dv.view(1, -1, 1)
        adam_step(self.v_opt, self.v.net.grads(_backward(self._views["v"], cache, dv, self._prec)))
        return loss, v

    @torch.no_grad()
    def _update_q(self, obs: Tensor, act: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        """Adam step on L_Q = Σ_i mean((Q_i(s, a) − y)²), y = r + γ (1 − d) V(s'); returns (loss, Q)."""
        cache: list = []
        q = _forward(self._views["q"], torch.cat([obs, act], dim=-1), cache, self._prec).squeeze(-1)
        loss = q_loss(q, y)
        dq = (q - y).mul(2.0 / q.shape[1])
        adam_step(self.q_opt, self.q.grads(_backward(self._views["q"], cache, dq.unsqueeze(-1), self._prec)))
        return loss, q

    @torch.no_grad()
    def _update_policy(self, obs: Tensor, act: Tensor, adv: Tensor) -> tuple[Tensor, Tensor]:
        """One Adam step on L_π = −E[w(A) log π(a|s)] with detached weights; returns (loss, weights)."""
        c, pi = self.config, self.actor
        w = advantage_weights(adv.detach(), c.beta, c.beta_convention, c.exp_adv_clip)
        gain = self.actor_gain_input(obs)
        if len(self.actor_columns) < self.obs_dim:
            obs = obs.index_select(1, self._actor_idx)
        cache: list = []
        t = torch.tanh(_forward(self._views["actor"], obs, cache, self._prec)[0])
        mean = t if gain is None else t * gain
        log_std = pi.log_std.detach()
        ls = log_std.clamp(pi.log_std_min, pi.log_std_max)
        logp, z = gaussian_log_prob(act, mean, ls)
        loss = awr_loss(logp, w)
        g = w.mul(-1.0 / w.shape[0]).unsqueeze(-1)  # dL/dlogπ, (B, 1)
        d_ls = (g * (z.square() - 1.0)).sum(0)
        d_log_std = d_ls * ((log_std >= pi.log_std_min) & (log_std <= pi.log_std_max))
        d_f = (g * z * torch.exp(-ls)) * (1.0 - t.square())  # through tanh
        if gain is not None:
            d_f = d_f * gain  # through μ = tanh(f) ⊙ g_max u
        grads = pi.net.grads(_backward(self._views["actor"], cache, d_f.unsqueeze(0), self._prec))
        adam_step(self.actor_opt, [d_log_std, *grads])  # parameters(): log_std first
        return loss, w

    def _update_policy_ddpg_bc(self, obs: Tensor, act: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """One Adam step on L_π = −E[Q̄(s, μ)] / E|Q̄(s, μ) − V(s)| + bc_alpha E‖μ − a‖²
        (IQLConfig.policy_extraction "ddpg_bc"; Q̄ = min of the online critics, their weights and V fixed);
        autograd through μ only. Returns (loss, E‖μ − a‖²) detached; the log-std gets no gradient (the
        deployed action is μ)."""
        pi = self.actor
        gain = self.actor_gain_input(obs)
        critic_obs = self.critic_inputs(obs)
        if len(self.actor_columns) < self.obs_dim:
            obs = obs.index_select(1, self._actor_idx)
        params = list(pi.parameters())  # log_std first
        with torch.enable_grad():
            mean = pi(obs, gain)
            q = _forward(self._views["q"], torch.cat([critic_obs, mean], dim=-1), None, self._prec)
            q_bar = q.amin(dim=0)[:, 0]
            bc = (mean - act).square().sum(-1).mean()
            scale = (q_bar - v).abs().mean().detach().clamp_min(1e-8)
            loss = -q_bar.mean() / scale + self.config.bc_alpha * bc
            grads = torch.autograd.grad(loss, params, allow_unused=True)
        adam_step(
            self.actor_opt,
            [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads, strict=True)],
        )
        return loss.detach(), bc.detach()

    @torch.no_grad()
    def update(self, batch: Batch) -> dict[str, Tensor]:
        """One gradient step in ``config.update_order``; returns detached scalar tensors (no host sync).

        "policy_loss" and "weight_mean" are present only on policy steps (step ≡ 0 mod policy_update_period).
        """
        c = self.config
        obs_all, act, rew, mask, next_obs = batch
        obs, next_obs = self.critic_inputs(obs_all), self.critic_inputs(next_obs)
        policy_step = self.step % c.policy_update_period == 0
        sa = torch.cat([obs, act], dim=-1)
        q_bar = _forward(self._views["q_target"], sa, None, self._prec).amin(dim=0)[
            :, 0
        ]  # Q̄ = min_i Q_target,i
        if c.update_order == "rlkit":  # all from pre-update parameters
            next_v = self._v(next_obs)
            v_loss, v = self._update_v(obs, q_bar)
        else:  # jax: V step first; actor and Q target use the new V
            v_loss, v = self._update_v(obs, q_bar)
            if policy_step:
                v, next_v = self._v(torch.cat([obs, next_obs])).chunk(2)
            else:
                next_v = self._v(next_obs)
        out = {"v_loss": v_loss, "v_mean": v.mean(), "adv_mean": (q_bar - v).mean()}
        if policy_step and c.policy_extraction == "ddpg_bc":  # weight_mean logs E‖μ − a‖² there
            out["policy_loss"], out["weight_mean"] = self._update_policy_ddpg_bc(obs_all, act, v)
        elif policy_step:
            out["policy_loss"], w = self._update_policy(obs_all, act, q_bar - v)
            out["weight_mean"] = w.mean()
        y = rew + c.discount * mask * next_v
        out["q_loss"], q = self._update_q(obs, act, y)
        out["q1_mean"], out["q2_mean"] = q.mean(dim=1).unbind()
        soft_update(self._qt_params, self._q_params, c.target_tau)
        self.step += 1
        return out

    def critic_inputs(self, obs: Tensor) -> Tensor:
        """The columns of normalised observations (B, obs_dim) that Q and V read."""
        if len(self.critic_columns) < self.obs_dim:
            return obs.index_select(1, self._critic_idx)
        return obs

    @torch.no_grad()
    def evaluate(self, obs: Tensor, act: Tensor) -> dict[str, Tensor]:
        """Mean predicted Q1, Q2 and V on a fixed batch (normalised obs), in float32."""
        obs = self.critic_inputs(obs)
        q = self.q(obs, act)
        return {"eval_q1": q[0].mean(), "eval_q2": q[1].mean(), "eval_v": self.v(obs).mean()}

    # --- checkpoints ------------------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        return {"actor": self.actor, "q": self.q, "q_target": self.q_target, "v": self.v}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor_opt": self.actor_opt, "q_opt": self.q_opt, "v_opt": self.v_opt}

    def state_dict(self) -> dict[str, Any]:
        """Modules, optimizers, normalisation and step; tensors on ``self.device`` (the checkpoint writer
        copies them to the CPU, :func:`load_state_dict` moves them back to this IQL's device)."""
        sd: dict[str, Any] = {k: m.state_dict() for k, m in self.modules().items()}
        sd.update({k: o.state_dict() for k, o in self.optimizers().items()})
        sd.update(obs_mean=self.obs_mean, obs_std=self.obs_std, step=self.step)
        return sd

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        for k, m in self.modules().items():
            m.load_state_dict(sd[k])
        for k, o in self.optimizers().items():
            o.load_state_dict(sd[k])
        self.obs_mean = sd["obs_mean"].float().clone().to(self.device)
        self.obs_std = sd["obs_std"].float().clone().to(self.device)
        self.step = int(sd["step"])
