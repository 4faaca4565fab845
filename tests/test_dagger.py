"""DAgger with the automatic expert: labelled states join the train split only."""

from __future__ import annotations

import numpy as np
import pytest

from nasfm.control.expert import ExpertController
from nasfm.learn.dagger import DAggerLabeller, dagger
from nasfm.learn.datasets import build_policy_dataset
from nasfm.learn.train import train_all
from nasfm.perception.predictor import ConstantVelocityPredictor
from nasfm.sim.rollout import rollout
from nasfm.world.generate import generate
from nasfm.world.splits import split_indices


def test_dagger_aggregates_expert_labels_into_the_train_split():
    envs = [("K", i) for i in split_indices("K", "train", 2)]
    envs += [("K", split_indices("K", "val", 1)[0]), ("K", split_indices("K", "test", 1)[0])]
    specs = [generate(t, i, 0) for t, i in envs]
    base = build_policy_dataset("KL", rollout(specs, ExpertController()))

    def train(data, previous):
        return train_all("policy", data, models=["linear"]).models["linear"]

    policy, data, history = dagger(
        base, specs[:2], train, ConstantVelocityPredictor, iterations=1, log=lambda m: None
    )
    before, after = base.counts(), data.counts()
    assert after["val"] == before["val"] and after["test"] == before["test"]
    added = after["train"] - before["train"]
    assert added == history[0]["labelled"] > 0
    # the old samples are untouched and the standardisation comes from the train split
    assert np.array_equal(data.X[: base.samples], base.X)
    train_x = data.X[data.split == 0]
    np.testing.assert_allclose(data.standardisation.x(train_x).mean(axis=0), 0.0, atol=1e-9)
    assert len(data.sources) == len(base.sources) + 2
    assert all(s.split == "train" for s in data.sources[len(base.sources) :])
    assert policy.layout == base.layout


def test_labeller_flies_the_mixture_and_records_the_expert():
    spec = generate("K", 0, 0)
    base = build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=60))
    policy = train_all("policy", base, models=["naive"]).models["naive"]  # predicts zero
    from nasfm.control.nasfm import NASFMController

    lab = DAggerLabeller(NASFMController(policy), ExpertController(), beta=0.5)
    (ep,) = rollout([spec], lab, max_steps=30)
    labels = np.concatenate(lab.Y)
    # the naive learner commands 0, so the drone flew half the expert's command
    assert labels.shape == (30, 3)
    np.testing.assert_allclose(ep.drone_acc[:30], 0.5 * labels, atol=1e-12)


def _labelled(spec, beta, noise, seed=0, steps=90):
    base = build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=60))
    policy = train_all("policy", base, models=["naive"]).models["naive"]  # predicts zero
    from nasfm.control.nasfm import NASFMController

    lab = DAggerLabeller(NASFMController(policy), ExpertController(), beta, noise, seed)
    (ep,) = rollout([spec], lab, max_steps=steps)
    return lab, ep


def test_noise_injection_flies_the_noisy_command_and_records_the_clean_label():
    """DART (beta = 1, noise): the drone flies expert + noise; the label is the expert's."""
    spec = generate("K", 0, 0)
    lab, ep = _labelled(spec, beta=1.0, noise=0.5, seed=3)
    labels, kicks = np.concatenate(lab.Y), np.concatenate(lab.kicks)
    assert labels.shape == kicks.shape == (90, 3)
    flown = labels + kicks
    free = np.all(np.abs(flown) < 3.0, axis=1)  # inside the drone's 3 m/s² limit: not clipped
    assert free.sum() > 60
    np.testing.assert_allclose(ep.drone_acc[:90][free], flown[free], atol=1e-12)
    assert 0.4 < kicks.std() < 0.6
    # the same seed flies the same episode; another seed another one
    again, ep2 = _labelled(spec, beta=1.0, noise=0.5, seed=3)
    np.testing.assert_array_equal(ep2.drone_pos, ep.drone_pos)
    _, ep3 = _labelled(spec, beta=1.0, noise=0.5, seed=4)
    assert np.abs(ep3.drone_pos - ep.drone_pos).max() > 1e-3
    # the label is the expert's command in the state flown (its own, clean, choice)
    clean, _ = _labelled(spec, beta=1.0, noise=0.0)
    np.testing.assert_allclose(np.concatenate(clean.Y)[0], labels[0], atol=1e-12)


def test_a_negative_noise_is_refused():
    import pytest

    from nasfm.control.nasfm import NASFMController

    spec = generate("K", 0, 0)
    base = build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=30))
    policy = train_all("policy", base, models=["naive"]).models["naive"]
    with pytest.raises(ValueError, match="noise: -1.0 m/s² is not a standard deviation"):
        DAggerLabeller(NASFMController(policy), ExpertController(), 1.0, noise=-1.0)


def _kl_base(steps=90):
    spec = generate("K", 0, 0)
    return build_policy_dataset("KL", rollout([spec], ExpertController(), max_steps=steps))


def test_a_warm_start_begins_from_the_given_policy_and_refuses_another_network():
    import pytest

    from nasfm.learn.train import TrainConfig, fit

    base = _kl_base()
    first = fit("policy", "mlp3", base, TrainConfig(epochs=3))
    # a learning rate too small to move the weights: the warm start predicts what it started from
    still = fit("policy", "mlp3", base, TrainConfig(epochs=1, lr=1e-12), init=first)
    np.testing.assert_allclose(still.predict(base.X[:50]), first.predict(base.X[:50]), atol=1e-5)
    assert still.standardisation is first.standardisation
    assert still.metadata["training"]["warm_start"] == first.stem
    cold = fit("policy", "mlp3", base, TrainConfig(epochs=1, lr=1e-12))
    assert np.abs(cold.predict(base.X[:50]) - first.predict(base.X[:50])).max() > 1e-3
    other = fit("policy", "mlp5", base, TrainConfig(epochs=1))
    with pytest.raises(ValueError, match="warm start: policy-KL-mlp5 is not"):
        fit("policy", "mlp3", base, TrainConfig(epochs=1), init=other)


def test_the_beta_schedule_mixes_first_then_lets_the_learner_fly_alone():
    import pytest

    base = _kl_base(60)
    spec = generate("K", 1, 0)
    seen = []

    def train(data, previous):
        seen.append(previous)
        return train_all("policy", data, models=["naive"]).models["naive"]

    quiet = {"log": lambda m: None}
    _, _, history = dagger(base, [spec], train, ConstantVelocityPredictor, 3, **quiet)
    assert [h["beta"] for h in history] == [0.5, 0.0, 0.0]
    assert seen[0] is None and all(p is not None for p in seen[1:])  # later ones warm start
    _, _, history = dagger(base, [spec], train, ConstantVelocityPredictor, 2,
                           beta=lambda i: 0.5**i, **quiet)  # fmt: skip
    assert [h["beta"] for h in history] == [0.5, 0.25]
    with pytest.raises(ValueError, match="beta 1.5 of iteration 1 is not a share"):
        dagger(base, [spec], train, ConstantVelocityPredictor, 1, beta=(1.5,), **quiet)


def test_each_iteration_can_fly_its_own_environments():
    base = _kl_base(60)
    flown = []

    def envs(i):
        flown.append(i)
        return [generate("K", 100 + i, 0)]

    def train(data, previous):
        return train_all("policy", data, models=["naive"]).models["naive"]

    _, data, _ = dagger(base, envs, train, ConstantVelocityPredictor, 2, log=lambda m: None)
    assert flown == [1, 2]
    names = [s.name for s in data.sources[len(base.sources) :]]
    assert names == ["dagger1-K-0101", "dagger2-K-0102"]


def test_dagger_environments_are_fresh_per_iteration_and_never_validation_or_test():
    from nasfm.pipeline.learning import dagger_environments
    from nasfm.world.splits import SPLITS

    train_envs = [("K", 0), ("K", 1), ("L", 5)]
    envs = dagger_environments(train_envs, seed=0)
    first = [(s.env_type, s.meta.index) for s in envs(1)]
    assert first == train_envs
    second = [(s.env_type, s.meta.index) for s in envs(2)]
    third = [(s.env_type, s.meta.index) for s in envs(3)]
    count = {t: SPLITS[t].count for t in ("K", "L")}
    assert second == [("K", count["K"]), ("K", count["K"] + 1), ("L", count["L"])]
    assert third == [("K", count["K"] + 2), ("K", count["K"] + 3), ("L", count["L"] + 1)]
    # passers-by in every second fresh environment of the types named, never in the train ones
    crowded = dagger_environments(train_envs, seed=0, passers_by=("K",))
    assert [len(s.bots) > 0 for s in crowded(1)] == [False, False, False]
    assert [len(s.bots) > 0 for s in crowded(2)] == [False, True, False]
    assert crowded(2)[1].meta.name == f"K+passers-{count['K'] + 1:04d}"
    assert crowded(2)[0] == envs(2)[0]
    # the companion stands in every second fresh environment of the types named
    standing = dagger_environments(train_envs, seed=0, waits=("K",))
    assert [s.companion.wait is not None for s in standing(1)] == [False, False, False]
    assert [s.companion.wait is not None for s in standing(2)] == [False, True, False]
    assert standing(2)[1].meta.name == f"K+waits-{count['K'] + 1:04d}"
    assert standing(2)[1].companion.goals == envs(2)[1].companion.goals
    assert standing(3)[0] == envs(3)[0] and standing(3)[2] == envs(3)[2]


@pytest.fixture(scope="module")
def l_demos():
    """Six L demonstrations, and the 3-layer policy cloned from them (40 epochs)."""
    train_specs = [generate("L", i, 0) for i in range(6)]
    base = build_policy_dataset("KL", rollout(train_specs, ExpertController()))
    return train_specs, base, _train_l(base, None)


def _train_l(data, previous):
    init = None if previous is None else {"mlp3": previous}
    epochs = 40 if previous is None else 10
    return train_all("policy", data, epochs=epochs, models=["mlp3"], init=init).models["mlp3"]


def _fly_l(model, specs):
    """(episodes with contact, mean metric) of a policy on its own (no detector, no filter)."""
    from nasfm.control.nasfm import NASFMController
    from nasfm.learn.fastmlp import FastModel

    eps = rollout(specs, NASFMController(FastModel(model), ConstantVelocityPredictor()))
    return sum(ep.contacts > 0 for ep in eps), float(np.mean([ep.metric.mean() for ep in eps]))


def test_dagger_iterations_take_the_contacts_away_on_held_out_environments(l_demos):
    """Learning that learns: behaviour cloning on six L demonstrations touches people on
    held-out L environments and keeps a poor metric; five DAgger iterations (mixed once, then
    alone on fresh environments) fly the same held-out set cleanly, close to the expert.
    Measured: BC 2-5 episodes with contact of 6, metric 0.37; DAgger 0 of 6, 0.97 (seeds 0
    and 1)."""
    from nasfm.world.splits import SPLITS

    train_specs, base, clone = l_demos

    def envs(i):
        first = SPLITS["L"].count + (i - 2) * 6
        return train_specs if i == 1 else [generate("L", first + j, 0) for j in range(6)]

    policy, _, history = dagger(base, envs, _train_l, ConstantVelocityPredictor, 5, start=clone,
                                log=print)  # fmt: skip
    assert [h["beta"] for h in history] == [0.5, 0.0, 0.0, 0.0, 0.0]
    held_out = [generate("L", i, 0) for i in split_indices("L", "val", 6)]
    (bc_touched, bc_metric), (da_touched, da_metric) = (
        _fly_l(clone, held_out),
        _fly_l(policy, held_out),
    )
    assert bc_touched >= 2 and bc_metric < 0.6, (bc_touched, bc_metric)
    assert da_touched <= 1 and da_metric > 0.9, (da_touched, da_metric)


def test_noise_injection_teaches_the_recovery_from_a_kicked_start(l_demos):
    """DART: the expert flies with noise (beta 1, 0.5 m/s²) and its clean commands are the
    labels, so the demonstrations show the way back from off-course states. Started with a
    1.5 m/s kick on held-out L environments, the plain clone stays lost (metric 0.13) while
    the noise-trained one finds its companion again (0.38). It does not make it safe: it
    touched something as often (measured 5 vs 7 of 8) — that takes DAgger, above."""
    from nasfm.world.spec import Drone

    _, base, clone = l_demos

    def envs(i):
        return [generate("L", 200 + 6 * i + j, 0) for j in range(6)]

    dart, _, history = dagger(base, envs, _train_l, ConstantVelocityPredictor, 3, start=clone,
                              beta=(1.0, 1.0, 1.0), noise=0.5, log=print)  # fmt: skip
    assert all(h["beta"] == 1.0 and h["noise"] == 0.5 for h in history)
    held_out = [generate("L", i, 0) for i in range(90, 98)]
    kicked = [s.model_copy(update={"drone": Drone(position=s.drone.position,
                                                  velocity=(1.5, 1.5, -0.75))})
              for s in held_out]  # fmt: skip
    (_, plain_metric), (_, dart_metric) = _fly_l(clone, kicked), _fly_l(dart, kicked)
    assert plain_metric < 0.25 and dart_metric > plain_metric + 0.15, (plain_metric, dart_metric)


def test_a_robust_dagger_flies_its_iterations_under_the_conditions_in_turn():
    from nasfm.sim.conditions import PRESETS

    base = _kl_base(60)
    spec = generate("K", 1, 0)

    def train(data, previous):
        return train_all("policy", data, models=["linear"]).models["linear"]

    cycle = [PRESETS["quadrotor+mocap+gusts"], PRESETS["ardrone+onboard"]]
    quiet = {"log": lambda m: None}
    _, robust, history = dagger(base, [spec], train, ConstantVelocityPredictor, 3,
                                conditions=cycle, **quiet)  # fmt: skip
    labels = [c.label for c in cycle]
    assert [h["conditions"] for h in history] == [labels[0], labels[1], labels[0]]
    _, ideal, history = dagger(base, [spec], train, ConstantVelocityPredictor, 1, **quiet)
    assert history[0]["conditions"] == "ideal"
    # the same policy, expert and environment: the labelled states differ because the flight did
    n = base.samples
    first = slice(n, min(ideal.samples, robust.samples))
    assert np.abs(robust.X[first] - ideal.X[first]).max() > 1e-3


def test_a_variant_file_must_keep_its_name(tmp_path):
    import pytest

    from nasfm.learn.models import ModelMismatchError, load_model, save_model

    model = train_all("policy", _kl_base(30), models=["mlp3"], epochs=1).models["mlp3"]
    model.metadata["variant"] = "mlp3-dagger-robust"
    good = save_model(model, tmp_path / "policy-KL-mlp3-dagger-robust.npz")
    assert load_model(good, kind="policy").metadata["variant"] == "mlp3-dagger-robust"
    wrong = save_model(model, tmp_path / "policy-KL-mlp3-dagger.npz")
    with pytest.raises(ModelMismatchError, match="robust .*the name policy-KL-mlp3-dagger says"):
        load_model(wrong)
    plain = train_all("policy", _kl_base(30), models=["mlp3"], epochs=1).models["mlp3"]
    save_model(plain, tmp_path / "policy-KL-mlp3-dagger.npz")  # an unnamed variant: as before
    assert load_model(tmp_path / "policy-KL-mlp3-dagger.npz").name == "mlp3"


def test_a_model_of_a_stage_whose_name_holds_a_hyphen_loads_by_its_own_path(tmp_path):
    """``predictor-real-1s-mlp3.npz`` (the real-people study's 1-s predictor) is named by its
    metadata, never parsed back: it loads by the path it was saved to, and a copy under another
    stage's name is still refused."""
    from nasfm.learn.models import ModelMismatchError, load_model, save_model

    model = train_all("policy", _kl_base(30), models=["mlp3"], epochs=1).models["mlp3"]
    model.metadata["stage"] = "real-1s"
    path = save_model(model, tmp_path)
    assert path.name == "policy-real-1s-mlp3.npz"
    assert load_model(path).metadata["stage"] == "real-1s"
    other = save_model(model, tmp_path / "policy-real-mlp3.npz")
    with pytest.raises(ModelMismatchError, match="policy-real-1s-mlp3.npz"):
        load_model(other)


def test_near_weights_grow_with_the_repulsive_forces_and_are_capped():
    from nasfm.learn.train import near_weights

    names = ("fc_x", "fh_x", "fh_y", "fh_z", "fo_z", "v_x")
    X = np.zeros((4, 6))
    X[1, 1] = 2.0  # |F_h| = A_h (2): the drone at a person's offset d_h
    X[2, 4] = -0.5  # |F_o| = A_o / 2
    X[3, 1:5] = [30.0, 0.0, 0.0, 5.0]  # deep inside both: capped at 2
    np.testing.assert_allclose(near_weights(names, X, 3.0), [1.0, 4.0, 2.5, 7.0])


def test_loss_weighting_fits_the_states_near_people_and_surfaces_better():
    """Weight 8 on the near states lowers their error (measured 0.0186 against 0.0198 m²/s⁴
    unweighted, 15 epochs). In closed loop it did not help (module notes of ``train``)."""
    from nasfm.learn.train import TrainConfig, fit, near_weights

    base = _kl_base(400)
    X, Y = base.part("train")
    near = near_weights(base.feature_names, X, 1.0) > 1.5
    assert 20 < near.sum() < len(X) - 20

    def near_error(weight):
        model = fit("policy", "mlp3", base, TrainConfig(epochs=15, near_weight=weight))
        return float(np.mean((model.predict(X[near]) - Y[near]) ** 2))

    assert near_error(8.0) < 0.97 * near_error(0.0)


def test_a_randomised_dagger_flies_a_vehicle_drawn_per_batch_and_refuses_the_ideal_drone():
    from nasfm.sim.conditions import PRESETS

    base = _kl_base(60)
    specs = [generate("K", 1, 0)]

    def train(data, previous):
        return train_all("policy", data, models=["linear"]).models["linear"]

    quiet = {"log": lambda m: None}
    cond = PRESETS["ardrone+onboard"]
    _, _, history = dagger(base, specs, train, ConstantVelocityPredictor, 2, conditions=cond,
                           randomise=True, seed=3, **quiet)  # fmt: skip
    assert [h["conditions"] for h in history] == [cond.label + ", randomised"] * 2
    draws = [h["draws"] for h in history]
    assert all(len(d) == 1 and "vehicle tau_velocity" in d[0] for d in draws)
    assert draws[0] != draws[1]  # each iteration (and each batch) draws its own vehicle
    _, _, again = dagger(base, specs, train, ConstantVelocityPredictor, 2, conditions=cond,
                         randomise=True, seed=3, **quiet)  # fmt: skip
    assert [h["draws"] for h in again] == draws  # seeded
    with pytest.raises(ValueError, match="no vehicle to randomise"):
        dagger(base, specs, train, ConstantVelocityPredictor, 1, randomise=True, **quiet)


def test_dagger_environments_add_fresh_ones_of_types_the_stage_does_not_train_on():
    """``also``: from iteration 2 on, n fresh environments per iteration of each type named,
    numbered from ALSO_START (past every thesis set), the stage's own ones unchanged."""
    from nasfm.pipeline.learning import ALSO_START, dagger_environments
    from nasfm.world.splits import SPLITS

    train_envs = [("K", 0), ("K", 1), ("L", 5)]
    plain = dagger_environments(train_envs, seed=0)
    more = dagger_environments(train_envs, seed=0, also={"C": 2})
    assert more(1) == plain(1)  # the train environments alone
    second, third = more(2), more(3)
    assert second[:3] == plain(2)
    assert [(s.env_type, s.meta.index) for s in second[3:]] == [("C", ALSO_START),
                                                              ("C", ALSO_START + 1)]  # fmt: skip
    assert [s.meta.index for s in third[3:]] == [ALSO_START + 2, ALSO_START + 3]
    assert all(SPLITS[t].count <= ALSO_START for t in SPLITS)
    assert second[3].canopies  # C: trees with canopies, and passers-by


def test_the_variant_taught_among_a_test_type_is_checked_by_name_stage_and_network(tmp_path):
    import pytest

    from nasfm.learn.models import ModelMismatchError, load_model, save_model
    from nasfm.pipeline.learning import Place, dagger_stage
    from nasfm.pipeline.settings import ReproduceSettings
    from nasfm.stages import VARIANTS, Variant

    among = VARIANTS["mlp3-wide-dagger-canopies"]
    assert (among.stages, among.network, among.types) == (("KL",), "mlp3-wide", ("C",))
    assert not among.ours and among.best is None
    model = train_all("policy", _kl_base(30), models=["mlp3-wide"], epochs=1).models["mlp3-wide"]
    model.metadata["variant"] = among.name
    save_model(model, tmp_path / f"policy-KL-{among.name}.npz")
    # copied over the run's wide DAgger policy, it is refused by name
    wrong = save_model(model, tmp_path / "policy-KL-mlp3-wide-dagger.npz")
    with pytest.raises(ModelMismatchError, match="canopies .*name policy-KL-mlp3-wide-dagger says"):
        load_model(wrong)
    place = Place(ReproduceSettings(quick=True), tmp_path / "cache", tmp_path, print)
    for stage in ("AB", "D", "Lab"):  # a variant of stage KL only
        with pytest.raises(ValueError, match=f"not a DAgger variant of stage {stage}"):
            dagger_stage(place, stage, None, {}, among)
    with pytest.raises(ValueError, match="not a DAgger variant"):
        dagger_stage(place, "KL", None, {}, VARIANTS["mlp3-wide"])
    # a row that cannot be: taught among a test type is DAgger's, of one stage, never the best
    for bad in ({"dagger": False}, {"stages": ("KL", "Lab")}, {"best": 1}):
        with pytest.raises(ValueError, match="variant bad"):
            Variant(**{"name": "bad", "network": "mlp3", "dagger": True, "among": (("C", 1),),
                       "stages": ("KL",), **bad})  # fmt: skip
    assert ReproduceSettings(quick=True).among_count(35) == 2
    assert ReproduceSettings().among_count(35) == 35


def _hold_drift(model, specs) -> float:
    """The largest wait drift (after the hold test's settling) of a policy on its own."""
    from nasfm.control.nasfm import NASFMController
    from nasfm.evaluation.robustness import HOLD_SETTLE_S, flight_symptoms
    from nasfm.learn.fastmlp import FastModel

    eps = rollout(specs, NASFMController(FastModel(model), ConstantVelocityPredictor()))
    return max(s["wait_drift_m"] for s in flight_symptoms(eps, settle_s=HOLD_SETTLE_S))


def test_dagger_among_standing_companions_teaches_the_drone_to_hold_still():
    """Stage AB's companion never stands, so neither its demonstrations nor plain DAgger show
    a drone beside a standing person; the same DAgger with every second fresh environment
    one whose companion waits at its goals (``dagger_environments(..., waits=...)``) teaches
    it: on held-out hold-test episodes the policy wanders less far. Measured (eight A
    demonstrations, four iterations, largest drift of four episodes): 0.69 m plain, 0.28 m
    among standing companions (the behaviour-cloned start 5.9 m)."""
    from nasfm.evaluation.robustness import hold_specs
    from nasfm.pipeline.learning import dagger_environments

    train = [("A", i) for i in range(8)]
    base = build_policy_dataset("AB", rollout([generate(t, i, 0) for t, i in train],
                                              ExpertController()))  # fmt: skip

    def fit_ab(data, previous):
        init = None if previous is None else {"mlp3": previous}
        return train_all("policy", data, epochs=40 if previous is None else 10,
                         models=["mlp3"], init=init).models["mlp3"]  # fmt: skip

    clone = fit_ab(base, None)
    held_out = hold_specs(split_indices("A", "val", 4), 0)
    drift = {}
    for waits in ((), ("A",)):
        envs = dagger_environments(train, 0, waits=waits)
        policy, _, _ = dagger(base, envs, fit_ab, ConstantVelocityPredictor, 4, start=clone)
        drift[waits] = _hold_drift(policy, held_out)
    assert drift[("A",)] < 0.6 * drift[()], drift
