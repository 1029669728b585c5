"""The trainer's configuration: a frozen dataclass whose defaults are the thesis' Table A.1."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from gpbppo.choices import check_choice
from gpbppo.envs.registry import ROLLOUTS, portable_env_id, resolve_env_id
from gpbppo.mixed_precision import PRECISIONS, check_precision
from gpbppo.networks import check_preference_input, check_symmetry
from gpbppo.networks.symmetry import AUTO, SYMMETRIES
from gpbppo.preferences import validate_preference, validate_sampling

VALUE_LOSSES = ("vector", "scalar")
# the preference modes (``PPOConfig.preference_mode``): GPB PPO samples, standard PPO fixes
SAMPLED = "sampled"
FIXED = "fixed"
# the integer fields that must be >= 1 (the command line refuses others when parsing them)
POSITIVE_INTS = (
    "total_steps",
    "num_envs",
    "num_steps",
    "num_epochs",
    "num_minibatches",
    "resample_every",
    "trunk_features",
    "head_features",
    "space_to_depth",
    "attention_heads",
)
# the integer fields that may be 0 (off)
NONNEGATIVE_INTS = ("attention_layers", "relabel_preferences")


@dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of GPB PPO (and of standard PPO, which fixes ``preference``)."""

    preset: str = "thesis"
    """The preset this config started from (``gpbppo.presets``; "thesis": Table A.1). Recorded in
    run.json and checkpoints; fields set explicitly may differ from the preset's values."""
    env_id: str = "gather-2obj"
    """Environment id: gather-2obj, gather-3obj, deep-sea-treasure-v0, resource-gathering-v0
    (JAX, ``gpbppo.make``), any other MO-Gymnasium id such as four-room-v0 (see ``rollout``),
    or a gathering variant: a .toml/.json file (docs/variants.md), a registered variant's name,
    or in Python a ``GatheringSpec``, ``Variant`` or dict; the config holds the variant's name
    and ``to_dict`` its whole definition (so run.json and checkpoints reload without the file)."""
    rollout: str = "auto"
    """Where the rollout runs: "jax" (compiled with the update; the library's environments),
    "host" (MO-Gymnasium vector environments stepped in Python, feeding the same learner), or
    "auto" (JAX where the id has a JAX version, else host)."""
    total_steps: int = 9_000_000
    """Environment steps over all parallel environments (Table A.1: 9e6)."""
    num_envs: int = 16
    """Parallel environments, each with its own preference."""
    num_steps: int = 32
    """Rollout length per environment per update ("batch size: 32 time steps")."""
    num_epochs: int = 5
    """PPO epochs over each rollout."""
    num_minibatches: int = 4
    """Minibatches per epoch; must divide ``num_envs * num_steps``."""
    learning_rate: float = 3e-4
    """Adam step size at the start of training."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over training."""
    gamma: float = 0.995
    """Discount factor of every objective's return, in [0, 1]."""
    gae_lambda: float = 0.98
    """GAE's lambda: 0 is one-step TD, 1 the Monte Carlo return; in [0, 1]."""
    clip_eps: float = 0.1
    """PPO's clipping range: the probability ratio is clipped to [1 - eps, 1 + eps]."""
    ent_coef: float = 0.01
    """Weight of the policy's entropy bonus in the loss."""
    vf_coef: float = 0.5
    """Weight of the value loss in the loss."""
    max_grad_norm: float = 0.5
    """Gradients are clipped to this global norm before each Adam step."""
    sampling: str = "float"
    """Training preference distribution: "float" (Dirichlet(1)), "0.05" or "0.1" (simplex grids),
    "corners:P" (a one-hot corner with probability P, else Dirichlet(1)) or "dirichlet:A"
    (Dirichlet(A, ..., A): A > 1 draws the inside of the simplex more often, A < 1 its
    edges)."""
    preference: tuple[float, ...] | None = None
    """Fixed preference for every environment: standard PPO. ``None``: GPB PPO (sampled)."""
    resample_every: int = 4
    """Episodes after which each environment draws a fresh preference."""
    value_loss: str = "vector"
    """"vector": per-objective GAE targets, MSE averaged over objectives; "scalar": the thesis'
    scalarised target ``w . V_vec`` against the scalarised return."""
    normalize_rewards: bool = False
    """Divide reward vectors by a running std of the discounted scalarised return."""
    normalize_advantages: bool = True
    """Normalise the scalarised advantages of each minibatch to zero mean and unit std."""
    preference_input: str = "planes"
    """How the preference enters the grid network besides the heads' concatenation: "planes"
    (the thesis' K constant input planes), "weighted" (also a plane of each cell's item value
    w . items) or "scaled" ("weighted" with each item plane k multiplied by w_k, so an objective
    of weight 0 is not seen)."""
    film: bool = False
    """Grid observations: FiLM (Perez et al., 2018) of every conv and the dense trunk by w, on
    top of any ``preference_input`` (multiplicative conditioning; zero-initialised, so training
    starts from the network without it). Off: the thesis' network."""
    relabel_preferences: int = 0
    """GPB PPO: each update also learns from its rollout under this many other preferences per
    environment (drawn from ``sampling``), with V-trace advantages and value targets from the
    vector critic at those preferences (the actions were chosen under the played one). 0: the
    thesis' loss; M multiplies the update's network passes by about 1 + M."""
    sample_symmetry: str = "none"
    """Gathering grids: each epoch trains on every transition mapped by an element of this
    group of the grid's symmetries (``networks.symmetry``: "flips" or "dihedral"), drawn at
    random per transition: its observation's grid and its action mapped together, its
    advantage and value targets kept (a symmetry maps a layout's returns onto themselves), its
    old log-probability too: the clipped ratio pi(g a | g s) / pi_old(a | s) is then the
    importance ratio of the mapped transition, whose behaviour policy is the old one mapped, and
    the trust region pulls the policy towards equivariance. Data augmentation at no extra
    network passes, unlike ``symmetry``'s average. "auto": the largest group the environment
    keeps (dihedral on an open square, flips on a rectangle, none where its walls or its
    vector observations keep neither), so that one preset serves every layout. "none": the
    thesis' loss."""
    observe_time: bool = False
    """Gathering grids: observe the time to go as one more input plane and treat the horizon as
    terminal (no bootstrap). The thesis does neither, which makes its objective an infinite-
    horizon discounted one scored over a finite episode (docs/spec.md §3)."""
    egocentric: bool = False
    """Gathering grids: the network sees the grid re-centred on the agent, a (2H-1, 2W-1)
    view in which cells beyond the border read as walls (``networks.egocentric_view``). The
    thesis sees the grid as it is."""
    mask_no_ops: bool = False
    """Gathering grids: the actions that would leave the agent where it is (a move into a wall,
    the border or an item; a collect towards a cell without an item) get probability 0, read
    from the observation (``networks.no_op_actions``). No optimal plan takes one, so the
    optimum is unchanged. The thesis samples all 8 actions."""
    direction_logits: bool = False
    """Gathering grids, with ``mask_no_ops``: one logit per direction, shared by its move and
    its collect (the mask leaves the one that moves the agent), so the actor head has 4 outputs
    (``networks.direction_groups``). With a logit each, the mask shows the policy which
    neighbours hold an item, including those its input hides (``preference_input`` "scaled"
    at a weight of 0), and the policy walks into items worth nothing. The thesis: 8 logits."""
    space_to_depth: int = 1
    """Grid observations: fold each b x b patch of cells (of the egocentric view where that is
    on) into the channels before the conv trunk (``networks.space_to_depth``): a lossless
    rearrangement that divides the cells the trunk convolves by b * b. 1: the thesis' trunk."""
    conv_features: tuple[int, ...] = (32, 32)
    """Channels of each 3x3 conv layer of the grid trunk (gathering environments)."""
    attention_layers: int = 0
    """Grid observations: self-attention blocks over the cells between the last conv layer and
    the dense trunk (``networks.CellAttention``: every cell attends to every other, with a
    learned bias per relative offset; each block starts as the identity). 0: the thesis'."""
    attention_heads: int = 4
    """Heads of each attention block; must divide the last conv layer's channels."""
    symmetry: str = "none"
    """Gathering grids: average the network's outputs over the grid's symmetries
    (``networks.symmetry``): "flips" (the two mirrorings and the half turn) or "dihedral" (also
    the quarter turns and the transposes; square grids). The network is then equivariant, as
    the optimal policy is on a layout its symmetries map onto itself, with the same parameters
    (so a run trained without it can be averaged afterwards) and |G| times the forward compute.
    "none": the thesis' network."""
    trunk_features: int = 128
    """Width of the dense layer after the conv trunk."""
    head_features: int = 128
    """Hidden width of the actor and critic heads (2 dense layers each)."""
    mlp_features: tuple[int, ...] = (128, 128)
    """Dense trunk widths for vector observations (MO-Gymnasium environments)."""
    precision: str = "float32"
    """The network's matmuls and convolutions: "float32", or "bf16" (bf16 operands, fp32
    accumulation; parameters, optimiser state, losses and GAE stay float32)."""
    squash_actions: bool = False
    """Continuous actions (a ``Box`` action space): pass the Gaussian's samples through tanh,
    with the log-probability's change of variables (actions in (-1, 1), then clipped to the
    space's bounds). Off: the raw Gaussian sample, clipped to the bounds by the environment."""
    log_std_init: float = 0.0
    """Continuous actions: the Gaussian's initial log standard deviation."""
    state_dependent_std: bool = False
    """Continuous actions: the log-std is an output of the actor head (clipped to [-5, 2]),
    not one learned vector shared by every state."""
    normalize_observations: bool = False
    """Vector observations: standardise them by a running mean and variance (kept with the
    parameters, so checkpoints and evaluation use the same), clipped to [-10, 10]."""

    def __post_init__(self):
        # a variant (file, spec, dict) becomes its registered name: the string every caller
        # and log line takes (registry.resolve_env_id); an id stays as it is
        object.__setattr__(self, "env_id", resolve_env_id(self.env_id))

    # ---------------------------------------------------------------- derived
    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        return self.total_steps // self.batch_size

    @property
    def preference_mode(self) -> str:
        """``"fixed"`` (standard PPO: every environment trains at ``preference``) or
        ``"sampled"`` (GPB PPO: each environment draws its own from ``sampling``).

        Derived from whether ``preference`` is set rather than stored, so run.json files of
        either mode (``preference`` null or a list) load as they are."""
        return SAMPLED if self.preference is None else FIXED

    @property
    def is_standard_ppo(self) -> bool:
        return self.preference_mode == FIXED

    def replace(self, **changes) -> PPOConfig:
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_preset(cls, name: str = "thesis", **changes) -> PPOConfig:
        """The config of preset ``name`` (``gpbppo.presets``) with ``changes`` on top: a
        preset's values over the defaults, then the caller's, and ``preset`` set to ``name``."""
        from gpbppo.presets import get_preset  # the presets' values are configs' fields

        return cls(**{**get_preset(name).values, **changes, "preset": name})

    # ------------------------------------------------------------- validation
    def validate(self, num_objectives: int | None = None) -> PPOConfig:
        """Check every field; raise ``ValueError`` naming the field, value and expectation."""
        for name in POSITIVE_INTS:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"config.{name} must be a positive integer, got {value!r}")
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"config.num_minibatches={self.num_minibatches} must divide num_envs * "
                f"num_steps = {self.batch_size}"
            )
        if self.total_steps < self.batch_size:
            raise ValueError(
                f"config.total_steps={self.total_steps} is below one update "
                f"(num_envs * num_steps = {self.batch_size})"
            )
        for name, lo, hi in (
            ("gamma", 0.0, 1.0),
            ("gae_lambda", 0.0, 1.0),
            ("clip_eps", 0.0, 1.0),
        ):
            value = getattr(self, name)
            if not (lo <= value <= hi):
                raise ValueError(f"config.{name} must be in [{lo}, {hi}], got {value!r}")
        for name in ("learning_rate", "ent_coef", "vf_coef", "max_grad_norm"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value >= 0):
                raise ValueError(f"config.{name} must be a number >= 0, got {value!r}")
        from gpbppo.presets import get_preset

        get_preset(self.preset)  # ValueError naming the known presets
        validate_sampling(self.sampling, "config.sampling")
        check_preference_input(self.preference_input, "config.preference_input")
        check_choice(self.value_loss, VALUE_LOSSES, "config.value_loss")
        check_choice(self.rollout, ROLLOUTS, "config.rollout")
        if not self.mlp_features or any(not isinstance(f, int) or f < 1 for f in self.mlp_features):
            raise ValueError(
                f"config.mlp_features must be positive integers, got {self.mlp_features!r}"
            )
        if not self.conv_features or any(
            not isinstance(f, int) or f < 1 for f in self.conv_features
        ):
            raise ValueError(
                f"config.conv_features must be positive integers, got {self.conv_features!r}"
            )
        for name in NONNEGATIVE_INTS:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"config.{name} must be an integer >= 0, got {value!r}")
        if self.attention_layers and self.conv_features[-1] % self.attention_heads:
            raise ValueError(
                f"config.attention_heads={self.attention_heads} must divide the last conv "
                f"layer's channels, conv_features[-1] = {self.conv_features[-1]}"
            )
        check_symmetry(self.symmetry, "config.symmetry")
        check_choice(self.sample_symmetry, SYMMETRIES + (AUTO,), "config.sample_symmetry")
        check_precision(self.precision, name="config.precision")
        if self.relabel_preferences and self.preference is not None:
            raise ValueError(
                "config.relabel_preferences > 0 learns from other preferences: it needs GPB "
                "PPO (config.preference None), not a fixed preference"
            )
        if self.preference is not None:
            validate_preference(self.preference, num_objectives, name="config.preference")
        return self

    # ---------------------------------------------------------- serialisation
    def to_dict(self) -> dict:
        """The fields as JSON-ready values; a variant's ``env_id`` as its whole definition
        (``registry.portable_env_id``), which ``from_dict`` reads back in any process."""
        data = dataclasses.asdict(self)
        data["env_id"] = portable_env_id(self.env_id)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> PPOConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config fields: {', '.join(sorted(unknown))}")
        data = dict(data)
        if data.get("preference_input") == "film":
            # runs of before FiLM became its own field: the thesis' planes with FiLM
            data["preference_input"], data["film"] = "planes", True
        for name in ("conv_features", "mlp_features", "preference"):
            if data.get(name) is not None:
                data[name] = tuple(data[name])
        return cls(**data)


__all__ = ["FIXED", "POSITIVE_INTS", "PPOConfig", "PRECISIONS", "SAMPLED", "VALUE_LOSSES"]
