# KITTI odometry, the dataset LCCNet was built on: sequence 00 for validation and test, the others for training.
# Set dataset.root to the folder that holds sequences/NN/{image_2,velodyne,calib.txt}.

dataset:
  kind: kitti_odometry
  root: /data/kitti/odometry
  distortion: [0.0, 0.0, 0.0, 0.0, 0.0]  # image_2 is rectified
