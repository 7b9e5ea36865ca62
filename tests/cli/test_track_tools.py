"""`kinefuse calibrate` and `kinefuse measure`: the tracker's offline tools as subcommands (they were
`python -m` entry points of their modules before; the options and defaults are those)."""

import pytest

from kinefuse.cli.main import build_parser, main


def test_calibrate_and_measure_parse_with_their_defaults():
    p = build_parser()
    a = p.parse_args(["calibrate", "vonly-cpu", "--data", "D"])
    assert (a.run, a.data, a.episodes, a.every, a.max_frames, a.iterations) == (
        "vonly-cpu",
        "D",
        3,
        3,
        None,
        1,
    )
    assert a.diverged_data is None and a.diverged_episodes == 40
    m = p.parse_args(["measure", "vonly-cpu", "--data", "D"])
    assert (m.split, m.episodes, m.frames, m.occlusion, m.json, m.carry) == (
        "test",
        4,
        60,
        [0.0, 0.5],
        None,
        False,
    )


@pytest.mark.parametrize("cmd", ["calibrate", "measure"])
def test_an_unknown_checkpoint_is_one_line_exit_2(cmd, tmp_path, capsys):
    rc = main([cmd, "no-such-checkpoint", "--data", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith(f"kinefuse {cmd}: error: "), err
