# python -m hardware.calibrate_camera images=DIR pose_image=FILE [out=camera.yaml]   (docs/real_arm.md, section 5)
# python -m hardware.calibrate_camera print=board.pdf [board.square=0.03]           (the board to print)
defaults:
  - xl330
  - _self_
images: null          # folder of photos of the board (>= 4 views; 10-20 tilted views covering the image)
pose_image: null      # one photo of the board at its known place on the base (board_pose)
out: camera.yaml      # the camera YAML written (format selfmodel-camera/1)
capture: 0            # > 0: first take this many photos with camera.source into `images`
capture_interval: 2.0 # s between captured photos (move the board)
fix_k3: true          # keep k3 = 0 (a webcam's lens rarely needs it; frees the fit from a weak parameter)
print: null           # a .pdf or .png path: write the board at true size and stop
print_dpi: 300
board:                # must match the printed board
  squares_x: 7
  squares_y: 5
  square: 0.04        # m, measured on the print
  marker: 0.03        # m
  dictionary: DICT_4X4_50
board_pose:           # where the board stands for pose_image: its frame (origin = outer top-left chessboard corner,
                      # x along the printed rows, y down the page, z into the board) in the arm's base frame
                      # (the simulator's world: origin on the yaw axis at shoulder height, z up, x towards the
                      # camera; the table is at z = -0.12). Default: upright, face towards the camera, against
                      # the front of the base, centred, the chessboard's top edge 0.10 m above the origin.
  position: [0.06, -0.14, 0.10]                     # m
  rotation: [[0, 0, -1], [1, 0, 0], [0, -1, 0]]     # columns: board x (+y), y (down, -z), z (away from camera, -x)
