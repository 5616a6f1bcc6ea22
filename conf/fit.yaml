# `python -m selfmodel.denoise.iftsvm.fit`: fit the IFT-SVM-guided filters (nlm_iftsvm, median_iftsvm) and save
# them. Every argument is a Hydra override of this file: images=24 seed=0 scenes=arm report=true
out: selfmodel/denoise/weights   # folder for nlm_iftsvm.pt and median_iftsvm.pt
images: 24                       # training scenes (>= 2)
seed: 0
scenes: arm                      # arm (sim.arm renders) | synthetic (drawn robot-like scenes, no OpenGL)
report: false                    # also score the filters on held-out scenes and print the table
