import numpy as np
import pytest
import torch

from kinefuse.train.schedule import ResumableBatchSampler, apply_schedule, lr_factor, param_groups


class Toy(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.visual = torch.nn.Sequential(torch.nn.Linear(4, 4), torch.nn.BatchNorm1d(4))
        self.haptic = torch.nn.Linear(4, 4)
        self.head = torch.nn.Linear(8, 2)

    def forward(self, x):
        return self.head(torch.cat([self.visual(x), self.haptic(x)], -1))


def _step(model, opt):
    loss = model(torch.randn(8, 4, generator=torch.Generator().manual_seed(0))).pow(2).sum()
    opt.zero_grad()
    loss.backward()
    opt.step()


def test_haptic_branch_gets_the_multiplier():
    groups = {g["name"]: g for g in param_groups(Toy(), 1e-3, 2.5, 0.01)}
    assert groups["haptic"]["lr"] == pytest.approx(2.5e-3) and groups["visual"]["lr"] == pytest.approx(1e-3)
    assert groups["heads"]["lr"] == pytest.approx(1e-3)


def test_frozen_warmup_leaves_backbone_unchanged_then_thaws():
    torch.manual_seed(0)
    model = Toy()
    opt = torch.optim.AdamW(param_groups(model, 1e-2, 2.5, 0.1))
    before = {k: v.clone() for k, v in model.visual.state_dict().items()}
    head_before = model.head.weight.clone()
    model.train()
    for step in range(3):
        apply_schedule(opt, model, step, total_steps=10, warmup_steps=0, frozen_until_step=3)
        _step(model, opt)
    for k, v in model.visual.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert not torch.equal(model.head.weight, head_before)
    apply_schedule(opt, model, 3, total_steps=10, warmup_steps=0, frozen_until_step=3)
    _step(model, opt)
    assert not torch.equal(model.visual[0].weight, before["0.weight"])


def test_lr_factor_warmup_and_decay():
    assert lr_factor(0, 100, 10) == pytest.approx(0.1)
    assert lr_factor(10, 100, 10) == pytest.approx(1.0)
    assert lr_factor(100, 100, 10) == pytest.approx(0.05)
    assert all(lr_factor(s, 100, 10) >= lr_factor(s + 1, 100, 10) for s in range(10, 99))


def test_sampler_resumes_at_the_same_batches_and_shards_ranks():
    full = ResumableBatchSampler(50, 8, seed=3)
    it = iter(full)
    batches = [next(it) for _ in range(14)]  # crosses epoch boundaries (6 steps per epoch)
    resumed = iter(ResumableBatchSampler(50, 8, seed=3, start_step=9))
    assert [next(resumed) for _ in range(5)] == batches[9:]
    first_epoch = [i for b in batches[:6] for i, _ in b]
    assert len(set(first_epoch)) == 48  # no repeats within an epoch
    r0, r1 = (
        next(iter(ResumableBatchSampler(50, 4, 3, rank=0, world_size=2))),
        next(iter(ResumableBatchSampler(50, 4, 3, rank=1, world_size=2))),
    )
    assert [i for i, _ in r0 + r1] == [i for i, _ in batches[0]]
    assert len({s for _, s in r0 + r1}) == 8 and np.all([s >= 0 for _, s in r0])
