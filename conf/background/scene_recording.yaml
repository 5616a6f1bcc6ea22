# One scene recorded for a whole run, as a real robot records its room: background=scene with every split's
# frames one recording (train, validation and test in the same room, camera and arm look; the arm moving, the
# sensor drifting; docs/recordings.md). The study's scene cells (experiment=paper_grid). A segmenter of
# recordings (pipeline=ours) segments each split's recording as a whole.
defaults:
  - scene
  - _self_

recording_frames: ${data.n_train}   # the training split is one recording, and so is every split no longer than it
shared_scene: true                  # every split's recording in the same room
