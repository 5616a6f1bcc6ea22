from pathlib import Path

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from selfmodel.base.errors import user_error
from selfmodel.denoise import NLM, Wiener
from selfmodel.denoise.tune.command import compose_config, main, run
from selfmodel.denoise.tuned_file import read_tuned

CONF = Path(__file__).resolve().parents[2] / "conf"
TINY = ["data.resolution=32", "frames=6", "test_frames=4", "steps=3", "batch_size=3"]


@pytest.fixture()
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SELFMODEL_CACHE", str(tmp_path / "cache"))
    return tmp_path


def _node(name: str, **kw):
    return OmegaConf.merge(OmegaConf.load(CONF / "denoise" / f"{name}.yaml"), kw)


def test_command_tunes_saves_and_the_config_loads_it(workdir):
    out = workdir / "w.pt"
    res = run(["denoise=wiener", "noise=blur", "noise.sigma=2", *TINY, f"out={out}", "lr=0.2"])
    assert out.is_file() and res["path"] == str(out)
    assert set(res["test"]) == {"noisy", "before", "after"}
    for row in res["test"].values():
        assert set(row) == {"psnr", "iou", "boundary_f1"} and 0 <= row["iou"] <= 1
    saved = read_tuned(out)
    assert saved["meta"]["denoise"] == "wiener" and len(saved["history"]) == 3
    default = instantiate(_node("wiener"))
    tuned = instantiate(_node("wiener", tuned_path=str(out)))
    assert isinstance(tuned, Wiener)
    assert float(tuned.k.detach()) == pytest.approx(res["params_after"]["k"], rel=1e-6)
    assert float(tuned.k.detach()) != pytest.approx(float(default.k.detach()), rel=1e-3)  # lr 0.2 × 3 steps moves log K
    with pytest.raises(Exception, match="holds parameters of denoise=wiener") as e:  # Hydra wraps it
        instantiate(_node("nlm", tuned_path=str(out)))
    assert isinstance(user_error(e.value), ValueError)
    with pytest.raises(ValueError, match="this one has"):  # blind file into a known-sigma Wiener
        Wiener(sigma=2.0, tuned_path=str(out))


def test_nlm_file_round_trips_through_auto(workdir):
    # tuned with auto's 7x7 window, so that it fits auto's NLM (a 13x13 file is refused there)
    out, wide = workdir / "n.pt", workdir / "n13.pt"
    run(["denoise=nlm", "denoise.search_size=7", "noise=gauss", "noise.sigma=30", *TINY, f"out={out}", "lr=0.3"])
    h = float(NLM(search_size=7, tuned_path=str(out)).h_factor.detach())
    assert h != pytest.approx(0.7, rel=1e-3)
    auto_node = compose_config(["denoise=auto"])[0].denoise
    auto_cfg = OmegaConf.merge(auto_node, {"gauss": {"tuned_path": str(out)}})
    auto = instantiate(auto_cfg)
    assert float(auto.nlm.h_factor.detach()) == pytest.approx(h)
    run(["denoise=nlm", "noise=gauss", "noise.sigma=30", *TINY, f"out={wide}", "lr=0.3"])
    with pytest.raises(Exception, match=r"search_size 13 in the file, 7 here"):
        instantiate(OmegaConf.merge(auto_cfg, {"gauss": {"tuned_path": str(wide)}}))


def test_command_errors_are_one_line(workdir, capsys):
    assert main(["noise=sp", *TINY]) == 2
    assert main(["denoise=matched", "noise=sp", *TINY]) == 2
    assert main(["denoise=bm3d"]) == 2
    assert main(["denoise=nlm", "steps=x"]) == 2
    assert main(["denoise=nlm", "steps=0"]) == 2
    assert main(["denoise=nlm", "lr=-1"]) == 2
    assert main(["denoise=nlm", "stepz=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: denoise= is required (e.g. denoise=nlm noise=gauss)",
        "error: denoise=matched cannot load tuned parameters (its class takes no tuned_path)",
        "error: Could not find 'denoise/bm3d'; allowed: "
        "auto, matched, median, median_iftsvm, nlm, nlm_iftsvm, none, wiener",
        "error: steps must be an integer, got 'x'",
        "error: steps must be > 0, got 0",
        "error: lr must be > 0, got -1",
        "error: Could not override 'stepz'. Key 'stepz' is not in struct; to append to your config use +stepz=3",
    ]


def test_the_command_keys_are_hydra_overrides_of_conf_tune(workdir):
    cfg, opts, choices = compose_config(["denoise=nlm", "noise=gauss", "steps=4", "frames=5"])
    assert opts == {"steps": 4, "lr": 0.05, "batch_size": 8, "frames": 5, "test_frames": 64, "out": None}
    assert cfg.data.n_train == 5 and cfg.data.n_test == 64  # the data is sized from the command's keys
    assert choices["denoise"] == "nlm" and choices["noise"] == "gauss"
    cfg, _, _ = compose_config(["denoise=nlm", "frames=5", "data.n_train=7"])
    assert cfg.data.n_train == 7  # an explicit data key wins
