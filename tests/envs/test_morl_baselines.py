"""MORL-Baselines' algorithms take the gathering ids directly: Envelope Q-learning and PCN run a
few hundred steps on ``obs_format="flat"`` (CI installs morl-baselines 1.3.0 without its
dependencies, beside the CPU torch wheel: ``.ci/run``; skipped where either is missing)."""

import numpy as np
import pytest

pytest.importorskip("mo_gymnasium")
torch = pytest.importorskip("torch")
pytest.importorskip("morl_baselines")

import mo_gymnasium as mo_gym  # noqa: E402

import gpbppo  # noqa: E402, F401  (registers the gpbppo/ ids)

ENV_ID = "gpbppo/gather-2obj-v0"


@pytest.fixture(autouse=True)
def in_tmp_path(tmp_path, monkeypatch):
    # PCN saves its model under ./weights: keep it in the test's own directory
    monkeypatch.chdir(tmp_path)


@pytest.fixture(autouse=True)
def one_torch_thread():
    # on the busy 2-core machine torch's default threads run many times slower
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_envelope_trains_and_acts_on_the_flat_observation():
    from morl_baselines.multi_policy.envelope.envelope import Envelope

    env = mo_gym.make(ENV_ID, obs_format="flat")
    agent = Envelope(
        env,
        log=False,
        seed=0,
        device="cpu",
        net_arch=[32, 32],
        batch_size=16,
        buffer_size=1000,
        learning_starts=200,
        target_net_update_freq=50,
        num_sample_w=2,
    )
    agent.train(total_timesteps=300, eval_env=None, ref_point=np.zeros(2), eval_freq=10**9)
    assert agent.global_step == 300
    obs, _ = mo_gym.make(ENV_ID, obs_format="flat").reset(seed=0)
    action = agent.eval(obs, np.array([0.5, 0.5], np.float32))
    assert 0 <= int(action) < 8


def test_pcn_trains_and_evaluates_on_the_flat_observation():
    from morl_baselines.multi_policy.pcn.pcn import PCN

    env = mo_gym.make(ENV_ID, obs_format="flat")
    agent = PCN(
        env,
        scaling_factor=np.array([1.0, 1.0, 0.1]),  # the two returns and the horizon
        log=False,
        seed=0,
        device="cpu",
        hidden_dim=32,
        batch_size=32,
    )
    agent.train(
        total_timesteps=300,
        eval_env=mo_gym.make(ENV_ID, obs_format="flat"),
        ref_point=np.zeros(2),
        num_er_episodes=4,
        num_step_episodes=2,
        num_model_updates=5,
        max_return=np.full(2, 6.0, np.float32),
        num_points_pf=3,
    )
    assert agent.global_step >= 300
    returns, _, _ = agent.evaluate(mo_gym.make(ENV_ID, obs_format="flat"), np.full(2, 6.0), n=2)
    assert np.asarray(returns).shape[-1] == 2
