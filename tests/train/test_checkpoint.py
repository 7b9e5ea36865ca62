import json

import pytest
import torch

from kinefuse.errors import InputError
from kinefuse.models import checkpoint as mck
from kinefuse.train import checkpoint as ck


def test_model_round_trip_and_config(tmp_path):
    m = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.LayerNorm(4))
    m.register_buffer("stats", torch.arange(3.0))
    ck.save_model(tmp_path, m, {"encoder": "kinefuse"})
    m2 = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.LayerNorm(4))
    m2.register_buffer("stats", torch.zeros(3))
    mck.load_weights(tmp_path, m2)
    for a, b in zip(m.state_dict().values(), m2.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert mck.load_config(tmp_path)["encoder"] == "kinefuse"
    assert not list(tmp_path.glob("*.tmp"))


def test_rng_state_restores_torch_generator():
    torch.manual_seed(1)
    state = ck.rng_state()
    a = torch.rand(3)
    ck.set_rng_state(state)
    assert torch.equal(a, torch.rand(3))


def test_train_state_loads_with_weights_only_and_checks_pointer(tmp_path):
    opt_model = torch.nn.Linear(2, 2)
    opt = torch.optim.AdamW(opt_model.parameters())
    opt_model(torch.ones(1, 2)).sum().backward()
    opt.step()
    ck.save_train_state(tmp_path, 7, {"step": 7, "optimizer": opt.state_dict(), "rng": ck.rng_state()})
    state = ck.load_train_state(tmp_path)
    assert state["step"] == 7 and "state" in state["optimizer"]
    (tmp_path / ck.POINTER_FILE).write_text(json.dumps({"step": 9}))
    with pytest.raises(InputError, match="pointer"):
        ck.load_train_state(tmp_path)


def test_missing_run_folder_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="not a run folder"):
        mck.load_config(tmp_path)
    assert ck.load_train_state(tmp_path) is None


@pytest.mark.parametrize("seed", range(30))
def test_any_garbage_train_state_is_an_input_error(tmp_path, seed):
    """A damaged pickle can fail in any way inside torch.load (IndexError, ValueError, ...): each is the one
    clear error naming the file, never a traceback."""
    import numpy as np

    ck.save_train_state(tmp_path, 1, {"step": 1})
    data = (tmp_path / ck.STATE_FILE).read_bytes()
    rng = np.random.default_rng(seed)
    damaged = rng.bytes(4096) if seed % 2 else data[: int(rng.integers(1, len(data)))] + rng.bytes(64)
    (tmp_path / ck.STATE_FILE).write_bytes(damaged)
    with pytest.raises(InputError, match="corrupt or truncated training state"):
        ck.load_train_state(tmp_path)
