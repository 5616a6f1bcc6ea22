"""The self-model segments each training frame once when the image set is fixed (data.fresh_each_epoch=false)."""

from selfmodel.pipeline import MaskPipeline
from selfmodel.run.train import train
from tests.helpers import TINY, compose_config


def test_a_fixed_image_set_is_segmented_once_across_epochs_and_scoring(tmp_path, monkeypatch):
    seen = []
    forward = MaskPipeline.forward

    def counting(self, image, reference=None):
        seen.append(len(image))
        return forward(self, image, reference)

    monkeypatch.setattr(MaskPipeline, "forward", counting)
    # 40 training poses, batches of 8, 10 steps: two epochs; no validation during training.
    cfg = compose_config(tmp_path, tmp_path / "cache", [
        *TINY, "data.fresh_each_epoch=false", "trainer.max_steps=10", "trainer.val_check_interval=1000"])
    metrics = train(cfg)
    # every training frame once (the NN baseline reuses them all), and each of the 8 test images once (scoring's
    # second protocol: against the masks the pipeline makes of the test images)
    assert sum(seen) == 40 + 8
    assert metrics["test/train_mask_iou"] == 1.0
