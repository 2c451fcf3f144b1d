"""Beta policy for SB3: distribution properties, the network, save/load."""

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from densesumo.env import DenseMergeEnv
from densesumo.policies import BetaDistribution, BetaPolicy, count_parameters


def dist(params):
    return BetaDistribution(2).proba_distribution(th.as_tensor(params, dtype=th.float32))


def test_log_prob_finite_at_the_bounds():
    d = dist(th.randn(4, 4) * 3)
    for a in (-1.0, 1.0):
        lp = d.log_prob(th.full((4, 2), a))
        assert th.isfinite(lp).all()


def test_monte_carlo_entropy_matches_analytic():
    th.manual_seed(0)
    d = dist(th.tensor([[0.3, -1.2, 2.0, 0.1]]))
    x = th.stack([d.sample() for _ in range(20000)])
    mc = -d.log_prob(x.squeeze(1)).mean()
    assert mc.item() == pytest.approx(d.entropy().item(), abs=0.03)


def test_alpha_beta_at_least_one_and_deterministic_is_the_mean():
    d = dist(th.tensor([[-50.0, 0.0, 50.0, 0.0]]))
    a, b = d.distribution.concentration1, d.distribution.concentration0
    assert (a >= 1).all() and (b >= 1).all()
    mean = 2 * a / (a + b) - 1
    assert th.allclose(d.get_actions(deterministic=True), mean)
    # samples stay inside the action space
    assert d.sample().abs().max() <= 1


def test_log_prob_is_the_beta_density_on_minus_one_one():
    d = dist(th.tensor([[0.5, 0.5, 0.5, 0.5]]))
    grid = th.linspace(-0.999, 0.999, 2001)
    x = ((grid + 1) / 2)[:, None].expand(-1, 2)
    pdf = th.exp(d.distribution.log_prob(x) - np.log(2))
    integral = th.trapezoid(pdf[:, 0], grid)
    assert integral.item() == pytest.approx(1.0, abs=1e-2)
    assert th.isfinite(d.log_prob(th.zeros(1, 2))).all()


@pytest.fixture(scope="module")
def model():
    env = DenseMergeEnv(n_vehicles=10)
    m = PPO(BetaPolicy, env, n_steps=64, batch_size=32, device="cpu", seed=0)
    yield m
    env.close()


def test_network_shape_and_parameter_count(model, capsys):
    p = model.policy
    n = count_parameters(p)
    print(f"BetaPolicy parameters: {n}")
    assert 110_000 <= n <= 135_000  # the paper: "around 120,000"
    assert p.pi_features_extractor is not p.vf_features_extractor
    pi = {id(x) for x in p.pi_features_extractor.parameters()}
    vf = {id(x) for x in p.vf_features_extractor.parameters()}
    assert not pi & vf
    assert p.pi_features_extractor.conv_out == 32 * 24


def test_save_load_round_trip_gives_the_same_actions(model, tmp_path):
    env = DenseMergeEnv(n_vehicles=10)
    try:
        obs, _ = env.reset(seed=1)
        before = model.predict(obs, deterministic=True)[0]
        model.save(tmp_path / "m.zip")
        loaded = PPO.load(tmp_path / "m.zip", device="cpu")
        after = loaded.predict(obs, deterministic=True)[0]
        assert np.array_equal(before, after)
        assert isinstance(loaded.policy, BetaPolicy)
    finally:
        env.close()


def test_a_shipped_model_named_relative_to_the_checkout_loads_from_any_folder(tmp_path, monkeypatch):
    from densesumo.evaluation.policy import make_policy

    monkeypatch.chdir(tmp_path)
    p = make_policy("ppo:models/paper-e1/model.zip")  # densesumo record's default policies name it so
    assert p.name == "ppo:models/paper-e1/model.zip"


def test_the_frame_history_stacks_as_sb3s_frame_stack_does():
    import gymnasium as gym
    from stable_baselines3.common.vec_env.stacked_observations import StackedObservations

    from densesumo.actor import FrameHistory

    space = gym.spaces.Dict(grid=gym.spaces.Box(-2, 2, (4, 3, 5), np.float32),
                            ego=gym.spaces.Box(-3, 3, (9,), np.float32))
    sb3 = StackedObservations(2, 3, space, {"grid": "first", "ego": "last"})
    ours = FrameHistory(3, slots=2)
    rng = np.random.default_rng(0)

    def draw():
        return {"grid": rng.normal(size=(2, 4, 3, 5)).astype(np.float32),
                "ego": rng.normal(size=(2, 9)).astype(np.float32)}

    obs = draw()
    want = sb3.reset(obs)
    got = ours.push(obs)
    for t in range(12):
        assert all(np.array_equal(got[k], want[k]) for k in ("grid", "ego")), t
        obs = draw()
        dones = np.array([t % 5 == 4, t % 7 == 6])  # an episode ends: its slot starts over from the new obs
        infos = [{"terminal_observation": {k: v[i] for k, v in draw().items()}} if d else {}
                 for i, d in enumerate(dones)]
        want, _ = sb3.update(obs, dones, infos)
        for slot in np.flatnonzero(dones):
            ours.start(slot)
        got = ours.push(obs)


def _play_alike(env, seed, reference, session, steps, atol=None):
    """Play up to ``steps`` steps of ``seed`` on ``reference``'s actions, ``session`` (an ``ActorSession``) acting
    the same at each (bit for bit, or within ``atol``); the last observation."""
    obs, _ = env.reset(seed=seed)
    for t in range(steps):
        a = reference.act(obs)
        got = session.act({k: v[None] for k, v in obs.items()})[0]
        assert (np.array_equal(got, a) if atol is None else np.allclose(got, a, atol=atol)), t
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return obs


def test_a_widened_policy_acts_as_the_policy_it_was_widened_from():
    from densesumo.actor import ActorSession, BetaActor, load_state
    from densesumo.policies import frames_of, widen_history

    state = load_state("models/paper-e1/model.zip")
    wide = widen_history(state, 3, frames_of(state))
    assert frames_of(wide) == 3 and wide["mlp_extractor.policy_net.0.weight"].shape[1] == 64 + 27
    narrow, widened = BetaActor(state), BetaActor(wide)
    assert (narrow.history, widened.history) == (1, 3)
    env = DenseMergeEnv(drivers="mixed")
    try:
        _play_alike(env, 5, narrow, ActorSession(widened), 40, atol=1e-6)  # the older frames weigh nothing yet
    finally:
        env.close()
    with pytest.raises(ValueError, match="cannot be narrowed"):
        widen_history(wide, 1, 3)


def test_a_session_grows_to_the_slots_started_and_acts_for_the_first_b():
    """One session serves rollouts of any size: starting slot 2 makes room for three; a batch of two acts for
    slots 0 and 1 (as those slots alone would), leaving slot 2's frames as they were; more slots than started is
    refused with the reason."""
    from densesumo.actor import ActorSession, BetaActor, load_state
    from densesumo.policies import frames_of, widen_history

    state = load_state("models/paper-e1/model.zip")
    actor = BetaActor(widen_history(state, 2, frames_of(state)))
    rng = np.random.default_rng(0)

    def draw(b):
        return {"grid": rng.uniform(0, 1, (b, 4, 3, 101)).astype(np.float32),
                "ego": rng.uniform(-1, 1, (b, 9)).astype(np.float32)}

    grown, alone = ActorSession(actor), [ActorSession(actor) for _ in range(3)]
    for slot in range(3):
        grown.start(slot)
    assert grown.slots == 3
    for b in (3, 2, 2, 3):
        obs = draw(b)
        want = np.concatenate([alone[i].act({k: v[i:i + 1] for k, v in obs.items()}) for i in range(b)])
        assert np.array_equal(grown.act(obs), want), b
    with pytest.raises(ValueError, match="observations of 4 slots for a session of 3"):
        grown.act(draw(4))


def test_the_brake_policy_is_the_dense_start_ceilings_ego():
    """``brake`` never merges, stands still within the ceiling's 8 s, and collides while it still moves exactly on
    the seeds the ceiling counts as lost (1700000010, 12, 14 among these; results/fingerprint.json)."""
    from densesumo.ceiling import BRAKE_STEPS, dense_start_ceiling
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    kw = dict(lanes=3, n_vehicles=60, drivers="mixed", stop_and_go=0.0, gap_min=0.5, end_rule="strict")
    seeds = list(range(1700000008, 1700000016))
    lost = set(dense_start_ceiling(seeds, k=4, **kw).collided)
    assert {1700000010, 1700000012, 1700000014} <= lost
    policy = make_policy("brake")
    env = DenseMergeEnv(control=policy.control, **kw)
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            policy.reset(seed)
            moving_crash = False
            for _ in range(BRAKE_STEPS):
                obs, _, terminated, truncated, info = env.step(policy.act(obs, env))
                if terminated or truncated:
                    moving_crash = info["outcome"] == "collision"
                    break
                if env.state.ego.v <= 0.0:
                    break
            assert moving_crash == (seed in lost), seed
            assert env.state.ego.v <= 0.0 or moving_crash
            assert not info.get("strict_success") and not info.get("paper_success")
    finally:
        env.close()


def test_the_mode_actor_takes_the_beta_mode_as_the_authors_evaluation_did():
    """``ppo-mode:`` acts on (α − 1)/(α + β − 2) mapped onto [−1, 1]; where the Beta is flat it falls back to the
    mean (0); the mean actor is unchanged by it."""
    from densesumo.actor import BetaActor, load_state
    from densesumo.evaluation.policy import make_policy
    from densesumo.paths import locate

    state = load_state(locate("models/paper-e1/model.zip"))
    mean, mode = BetaActor(state), BetaActor(state, "mode")
    env = DenseMergeEnv(n_vehicles=30)
    try:
        obs, _ = env.reset(seed=1_800_000_003)
        grid, ego = (th.from_numpy(np.asarray(obs[k], dtype=np.float64))[None] for k in ("grid", "ego"))
        beta = th.distributions.Beta(*mean.concentrations(grid, ego))
        want_mode = (2 * beta.mode - 1).numpy().astype(np.float32)[0]
        want_mean = (2 * beta.mean - 1).numpy().astype(np.float32)[0]
        assert np.allclose(mode.act(obs), want_mode, atol=1e-6) and np.allclose(mean.act(obs), want_mean, atol=1e-6)
        assert not np.allclose(want_mode, want_mean)  # the two differ where the Beta is skewed
        assert np.array_equal(make_policy("ppo:models/paper-e1/model.zip").act(obs, env), mean.act(obs))
        p = make_policy("ppo-mode:models/paper-e1/model.zip")
        assert p.name == "ppo-mode:models/paper-e1/model.zip" and np.array_equal(p.act(obs, env), mode.act(obs))
    finally:
        env.close()
    flat = BetaActor(state, "mode")
    with th.no_grad():  # a head that always says α = β = 1 (softplus(−40) ≈ 0): no mode, the mean
        flat.head.weight.zero_()
        flat.head.bias.fill_(-40.0)
    assert np.array_equal(flat.act(obs), np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="action='median'"):
        BetaActor(state, "median")


def test_an_ensemble_acts_on_the_mean_of_its_members_actions_and_a_batch_as_its_rows():
    """``ppo-ensemble:A+B`` takes the mean of A's and B's deterministic actions, each as ``ppo:`` computes it; a
    batch of observations acts as each would alone; bad specs are refused with the reason."""
    from densesumo.errors import UserError
    from densesumo.evaluation.policy import make_policy
    from densesumo.evaluation.report import policy_label

    a, b = "models/paper-e1/model.zip", "models/paper-e2/model.zip"
    ens = make_policy(f"ppo-ensemble:{a}+{b}")
    pa, pb = make_policy(f"ppo:{a}"), make_policy(f"ppo:{b}")
    env = DenseMergeEnv(n_vehicles=30)
    try:
        obs_list = []
        for seed in (1_800_000_003, 1_800_000_004):
            obs, _ = env.reset(seed=seed)
            for _ in range(5):
                obs, *_ = env.step(pa.act(obs, env))
            obs_list.append(obs)
            want = ((pa.act(obs, env).astype(np.float64) + pb.act(obs, env)) / 2).astype(np.float32)
            got = ens.act(obs, env)
            assert got.dtype == np.float32 and np.array_equal(got, want)
            assert not np.array_equal(got, pa.act(obs, env))  # the members differ here: the mean is neither
        batch = {k: np.stack([o[k] for o in obs_list]) for k in ("grid", "ego")}
        alone = np.stack([ens.act(o, env) for o in obs_list])
        assert np.array_equal(ens.act_batch(batch, None), alone)
    finally:
        env.close()
    assert ens.shared and ens.control == "jerk" and ens.name == f"ppo-ensemble:{a}+{b}"
    assert policy_label(ens.name) == "PPO ensemble (paper-e1 + paper-e2)"
    for spec, why in ((f"ppo-ensemble:{a}", "two or more"), (f"ppo-ensemble:{a}+{a}", "named twice"),
                      (f"ppo-ensemble:{a}+", "two or more"), (f"ppo-ensemble:{a}+nowhere/model.zip", "not found")):
        with pytest.raises(UserError, match=why):
            make_policy(spec)


def _recurrent_policy(env):
    from densesumo.policies import RecurrentBetaPolicy

    return RecurrentBetaPolicy(env.observation_space, env.action_space, lambda _: 1e-4)


def test_a_recurrent_policy_started_from_a_feedforward_one_acts_exactly_as_it_did():
    """The LSTM's weights start at zero, so its output is 0 and features + output are the features: the recurrent
    actor's actions are the feedforward one's, bit for bit, until training moves them."""
    from densesumo.actor import ActorSession, BetaActor, load_state
    from densesumo.policies import is_recurrent, recurrent_from

    state = load_state("models/paper-e1/model.zip")
    env = DenseMergeEnv(drivers="mixed")
    try:
        fresh = {k: v.detach() for k, v in _recurrent_policy(env).state_dict().items()}
        assert is_recurrent(fresh) and not is_recurrent(state)
        assert not fresh["lstm_actor.weight_ih_l0"].any() and fresh["lstm_critic.bias_ih_l0"].sum() == 73.0
        grown = recurrent_from(state, fresh)
        ff, rec = BetaActor(state), BetaActor(grown)
        assert rec.recurrent and rec.memory_units == 73 and not rec.stateless
        obs = _play_alike(env, 1_800_000_007, ff, ActorSession(rec), 60)
    finally:
        env.close()
    with pytest.raises(TypeError, match="ActorSession"):
        rec.act(obs)
    bad = dict(fresh, **{"pi_features_extractor.grid_net.0.weight": th.zeros(32, 8, 3, 9)})
    with pytest.raises(ValueError, match="grid_net.0.weight"):
        recurrent_from(bad, fresh)


def test_the_recurrent_actor_is_sb3_contribs_policy_in_float64_and_a_batch_acts_as_its_slots():
    """With memory that matters (random LSTM weights), the session's deterministic actions are the trained
    RecurrentBetaPolicy's (its Beta mean, its LSTM states carried and cleared at an episode's start) to float32
    rounding; two slots in one batch act as each alone, bit for bit; a cleared slot forgets."""
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    from densesumo.actor import ActorSession, BetaActor

    env = DenseMergeEnv(n_vehicles=30)
    try:
        policy = _recurrent_policy(env)
        gen = th.Generator().manual_seed(0)
        with th.no_grad():
            for p in policy.lstm_actor.parameters():
                p.copy_(th.randn(p.shape, generator=gen) * 0.3)
        actor = BetaActor({k: v.detach() for k, v in policy.state_dict().items()})
        shape = (1, 1, actor.memory_units)
        episodes = []
        for seed in (1_800_000_011, 1_800_000_012):
            session, obs_seq, acts = ActorSession(actor), [], []
            obs, _ = env.reset(seed=seed)
            for _ in range(25):
                ours = session.act({k: v[None] for k, v in obs.items()})[0]
                obs_seq.append(obs)
                acts.append(ours)
                obs, _, term, trunc, _ = env.step(ours)
                if term or trunc:
                    break
            episodes.append((obs_seq, acts))
        # sb3-contrib's forward pass with the states carried, step by step, from a cleared memory
        for obs_seq, acts in episodes:
            states = RNNStates((th.zeros(shape), th.zeros(shape)), (th.zeros(shape), th.zeros(shape)))
            for t, (obs, ours) in enumerate(zip(obs_seq, acts, strict=True)):
                batch = {k: th.as_tensor(v[None]) for k, v in obs.items()}
                with th.no_grad():
                    theirs, _, _, states = policy.forward(batch, states, th.tensor([float(t == 0)]),
                                                          deterministic=True)
                assert np.allclose(theirs.numpy()[0], ours, atol=1e-5), t
        # both episodes in one batch of two slots, the second begun three steps later: each acts as alone
        both = ActorSession(actor, slots=2)
        (o1, a1), (o2, a2) = episodes
        n = min(len(o1), len(o2) + 3)
        for t in range(n):
            if t == 3:
                both.start(1)
            second = o2[t - 3] if t >= 3 else o1[t]
            got = both.act({k: np.stack([o1[t][k], second[k]]) for k in ("grid", "ego")})
            assert np.array_equal(got[0], a1[t])
            if t >= 3:
                assert np.array_equal(got[1], a2[t - 3]), t
        forgetful = ActorSession(actor)
        differs = 0
        for t, obs in enumerate(o1):
            forgetful.start(0)
            differs += not np.array_equal(forgetful.act({k: v[None] for k, v in obs.items()})[0], a1[t])
        assert differs >= len(o1) - 1  # the memory changes every action after the first
    finally:
        env.close()


def test_the_recurrent_policys_one_call_lstm_is_sb3_contribs_step_by_step_one():
    """Where episodes start only at a sequence's first step (how sb3-contrib cuts its minibatches), one LSTM call
    over the sequences gives sb3-contrib's step-by-step outputs and final states; a start mid-sequence takes its
    way."""
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    from densesumo.policies import RecurrentBetaPolicy

    gen = th.Generator().manual_seed(1)
    lstm = th.nn.LSTM(6, 6)
    n_seq, length = 5, 7
    features = th.randn(n_seq * length, 6, generator=gen)
    states = (th.randn(1, n_seq, 6, generator=gen), th.randn(1, n_seq, 6, generator=gen))
    for mid_start in (False, True):
        starts = th.zeros(n_seq, length)
        starts[[0, 3], 0] = 1.0
        if mid_start:
            starts[2, 4] = 1.0
        with th.no_grad():
            out, (h, c) = RecurrentBetaPolicy._process_sequence(features, states, starts.flatten(), lstm)
            ref, (rh, rc) = RecurrentActorCriticPolicy._process_sequence(features, states, starts.flatten(), lstm)
        assert th.allclose(out, features + ref, atol=1e-6) and th.allclose(h, rh, atol=1e-6)
        assert th.allclose(c, rc, atol=1e-6)


def test_a_bare_state_dict_file_loads_as_its_model_zip(tmp_path):
    """torch saves a zip of its own: the actor reads it as a state dict (weights only), not as a SB3 zip."""
    from densesumo.actor import BetaActor, load_state

    state = load_state("models/paper-e1/model.zip")
    th.save(state, tmp_path / "policy.pt")
    again = load_state(tmp_path / "policy.pt")
    assert again.keys() == state.keys() and all(th.equal(again[k], state[k]) for k in state)
    obs = {"grid": np.zeros((4, 3, 101), np.float32), "ego": np.zeros(9, np.float32)}
    assert np.array_equal(BetaActor(again).act(obs), BetaActor(state).act(obs))


def test_an_lstm_that_is_not_the_residual_one_is_refused_with_the_reason():
    from densesumo.actor import BetaActor, ModelFileError, load_state

    state = load_state("models/paper-e1/model.zip")
    for units, layer in ((73, "l1"), (32, "l0")):
        bad = dict(state, **{f"lstm_actor.weight_ih_{layer}": th.zeros(4 * units, units),
                             f"lstm_actor.weight_hh_{layer}": th.zeros(4 * units, units),
                             f"lstm_actor.bias_ih_{layer}": th.zeros(4 * units),
                             f"lstm_actor.bias_hh_{layer}": th.zeros(4 * units)})
        if layer == "l1":
            bad.update({k.replace("_l1", "_l0"): v for k, v in bad.items() if k.endswith("_l1")})
        with pytest.raises(ModelFileError, match="not the one-layer residual LSTM"):
            BetaActor(bad)
