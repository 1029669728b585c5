"""Models for the preference-inference study (docs/results/inference-*): standard-PPO experts
on both presets (one vmapped program each) and a 3-objective GPB PPO. Usage: python
scripts/inference_models.py (about 45 minutes on 2 CPU cores); writes runs/infer/."""

from gpbppo.ppo.config import PPOConfig
from gpbppo.training import train, train_many


def name(p):
    return "ppo-" + "-".join(f"{v:g}" for v in p)


P2 = [(1.0, 0.0), (0.7, 0.3), (0.5, 0.5), (0.2, 0.8), (0.0, 1.0)]
P3 = [(1.0, 0.0, 0.0), (0.1, 0.2, 0.7), (0.66, 0.32, 0.02), (0.33, 0.33, 0.34)]
root = "runs/infer"


def experts(env_id: str, prefs: list, folder: str) -> None:
    """Standard-PPO experts at ``prefs``, 4e5 steps each, as one vmapped program."""
    config = PPOConfig(env_id=env_id, total_steps=400_000, learning_rate=1e-3, preference=prefs[0])
    train_many(config, prefs, 0, [f"{root}/{folder}/{name(p)}" for p in prefs], progress=False)
    print(f"{folder} experts done", flush=True)


experts("gather-2obj", P2, "2obj")
train(
    PPOConfig(env_id="gather-3obj", total_steps=2_000_000, learning_rate=1e-3),
    seed=0,
    out=f"{root}/3obj/gpb",
    progress=False,
    resume=False,
)
print("3obj gpb done", flush=True)
experts("gather-3obj", P3, "3obj")
