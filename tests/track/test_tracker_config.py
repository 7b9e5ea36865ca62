"""`TrackerConfig`: the Tracker's options in one checked value, stored with the calibration."""

import dataclasses
import json
import warnings

import numpy as np
import pytest

from kinefuse.track import Tracker, TrackerConfig, TrackerInputError
from kinefuse.track.confidence import (
    DEFAULT_CALIBRATION,
    CalibrationWarning,
    load_calibration,
    save_calibration,
)
from kinefuse.track.pretrained import pretrained

K = np.array([[300.0, 0, 48.0], [0, 300.0, 36.0], [0, 0, 1.0]])


@pytest.fixture(scope="module")
def model():
    from kinefuse.models.factory import make_model

    return make_model("vonly", "smoke")


@pytest.mark.parametrize(
    "field, value",
    [
        ("iterations", 0),
        ("iterations", 1.5),
        ("bf16", "yes"),
        ("recovery", 1),
        ("hand_motion", None),
        ("contact_step", "no"),
        ("fold_batchnorm", 0),
        ("zero_modalities", ("force",)),
        ("runtime", "tensorrt"),
    ],
)
def test_a_bad_value_is_an_input_error_naming_the_field(field, value):
    with pytest.raises(TrackerInputError, match=f"^{field}: "):
        TrackerConfig(**{field: value})


def test_defaults_are_the_shipped_trackers_and_round_trip():
    c = TrackerConfig()
    assert (c.iterations, c.bf16, c.recovery, c.hand_motion, c.contact_step) == (
        None,
        False,
        True,
        True,
        False,
    )
    assert (c.zero_modalities, c.fold_batchnorm, c.runtime) == ((), True, None)
    d = TrackerConfig(iterations=1, zero_modalities="ft", runtime="torch")
    assert d.zero_modalities == ("ft",)  # one name is one modality, not its letters
    assert TrackerConfig.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    assert TrackerConfig.from_dict({"recovery": False}) == TrackerConfig(recovery=False)  # missing: defaults
    with pytest.raises(TrackerInputError, match="unknown option"):
        TrackerConfig.from_dict({"recover": False})
    with pytest.raises(TrackerInputError, match="unknown option"):
        c.replace(recover=False)


def test_the_calibration_stores_the_config_and_a_file_without_it_still_loads(tmp_path):
    shipped = pretrained("vonly-cpu") / "tracking.json"
    assert "tracker" not in json.loads(shipped.read_text())  # written before the entry
    assert load_calibration(shipped.parent).tracker is None
    cal = dataclasses.replace(DEFAULT_CALIBRATION, tracker=TrackerConfig(iterations=1, hand_motion=False))
    save_calibration(tmp_path, cal)
    assert json.loads((tmp_path / "tracking.json").read_text())["tracker"]["hand_motion"] is False
    assert load_calibration(tmp_path).tracker == cal.tracker
    save_calibration(tmp_path, DEFAULT_CALIBRATION)
    assert "tracker" not in json.loads((tmp_path / "tracking.json").read_text())
    d = {**cal.to_dict(), "tracker": {"recovery": "yes"}}
    (tmp_path / "tracking.json").write_text(json.dumps(d))
    from kinefuse.errors import InputError

    with pytest.raises(InputError, match="tracker: recovery: expected True or False"):
        load_calibration(tmp_path)


def test_a_tracker_without_a_config_takes_the_calibrations_else_the_defaults(model):
    stored = TrackerConfig(recovery=False, hand_motion=False, runtime="torch")
    cal = dataclasses.replace(DEFAULT_CALIBRATION, tracker=stored)
    trk = Tracker(model, "pencil", K=K, calibration=cal)
    assert trk.config == stored and not trk.recovery and not trk.hand_motion and trk.runtime == "torch"
    given = TrackerConfig(runtime="torch")
    assert Tracker(model, "pencil", K=K, calibration=cal, config=given).config == given
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        plain = Tracker(model, "pencil", K=K, config=None)
    assert plain.config == TrackerConfig() and plain.recovery and plain.hand_motion
    with pytest.raises(TrackerInputError, match="config: expected a TrackerConfig"):
        Tracker(model, "pencil", K=K, calibration=cal, config="fast")


def test_the_former_keywords_still_work_for_one_release(model):
    with pytest.warns(DeprecationWarning, match="config=TrackerConfig"):
        old = Tracker(model, "pencil", K=K, calibration=DEFAULT_CALIBRATION, recovery=False, runtime="torch")
    assert old.config == TrackerConfig(recovery=False, runtime="torch") and not old.recovery
    with pytest.raises(TypeError, match="recover"):
        Tracker(model, "pencil", K=K, calibration=DEFAULT_CALIBRATION, recover=False)
    with pytest.warns(DeprecationWarning), pytest.raises(TrackerInputError, match="^recovery: "):
        Tracker(model, "pencil", K=K, calibration=DEFAULT_CALIBRATION, recovery="no")
