import math

import numpy as np
import pytest

from densesumo.config import EgoConfig, RewardConfig, ScenarioConfig


def test_defaults_are_the_papers_experiment():
    c = ScenarioConfig()
    assert (c.lanes, c.n_vehicles, c.drivers, c.stop_and_go, c.gap_min_m) == (3, 60, "mixed", 0.0, 0.5)
    assert c.gap_range_m == pytest.approx((0.5, 3.2))
    assert (c.timeout_steps, c.success_steps) == (200, 25)


@pytest.mark.parametrize("field, value, needle", [
    ("n_vehicles", 0, "n_vehicles=0"),
    ("n_vehicles", 500, "n_vehicles=500"),
    ("gap_min_m", -1.0, "gap_min_m=-1.0"),
    ("lanes", 4, "lanes=4"),
    ("drivers", "polite", "drivers='polite'"),
    ("deadend_distance_m", (40.0, 5.0), "reversed"),
    ("gap_min_m", math.nan, "gap_min_m=nan"),
    ("stop_and_go", 1.5, "stop_and_go=1.5"),
    ("n_vehicles", 60.5, "n_vehicles=60.5"),
])
def test_bad_values_name_field_value_and_range(field, value, needle):
    with pytest.raises(ValueError) as err:
        ScenarioConfig(**{field: value})
    msg = str(err.value)
    assert needle in msg
    assert field in msg


def test_range_message_gives_allowed_range():
    with pytest.raises(ValueError, match=r"\[1, 100\]"):
        ScenarioConfig(n_vehicles=0)


def test_other_configs_validate():
    with pytest.raises(ValueError, match="form"):
        RewardConfig(form="dense")
    with pytest.raises(ValueError, match="accel_mps2"):
        EgoConfig(accel_mps2=(3.0, -4.0))


def test_config_is_frozen_and_serialisable():
    c = ScenarioConfig()
    with pytest.raises(AttributeError):
        c.lanes = 2  # type: ignore[misc]
    assert c.to_dict()["n_vehicles"] == 60
    assert c.replace(lanes=2).lanes == 2


def test_numpy_scalars_are_accepted_as_the_numbers_they_are():
    cfg = ScenarioConfig(n_vehicles=np.int64(60), lanes=np.int32(3), gap_min_m=np.float32(0.5),
                         v_des_mps=(np.float64(2.0), 5))
    assert cfg == ScenarioConfig(v_des_mps=(2.0, 5.0)) and type(cfg.n_vehicles) is int
    with pytest.raises(ValueError, match="n_vehicles"):
        ScenarioConfig(n_vehicles=np.float64(60.5))
