# Native rumpl_ros camera rig (format: docs/geometry.md, "Calibration YAML").
# Load with rumpl_ros.geometry.load_cameras_yaml(path) or load_cameras(path).
#
# Units: pixels for K / image_size, metres for positions. World frame REP-103
# (z up). Each camera's pose is given in exactly one of three forms:
#   camera_in_world: the TF pose of the *optical* frame in the world frame
#                    (what `lookup_transform(world, optical_frame)` returns;
#                    translation = camera centre, quaternion in x, y, z, w order);
#   world_to_camera: OpenCV extrinsics, x_cam = R @ X_world + t
#                    (R as a 3 x 3 matrix or rvec as a Rodrigues vector);
#   look_at:         camera centre `eye` looking at `target`, image y axis
#                    towards world -z, optional roll about the optical axis.
format: rumpl_cameras
version: 1
world_frame: world
cameras:
  cam_front:
    frame_id: cam_front_optical_frame
    image_size: [1280, 720]            # width, height
    K: [[910.0, 0.0, 640.0],
        [0.0, 910.0, 360.0],
        [0.0, 0.0, 1.0]]
    distortion_model: plumb_bob        # D: k1 k2 p1 p2 k3
    D: [-0.08, 0.03, 0.0005, -0.0003, 0.0]
    pose:
      camera_in_world:                 # 3 m in front of the origin, 2 m up, looking at (0, 0, 1)
        translation: [3.0, 0.0, 2.0]
        quaternion_xyzw: [-0.573635, -0.573635, 0.413453, 0.413453]
  cam_left:
    frame_id: cam_left_optical_frame
    image_size: [1920, 1080]
    K: [[1400.0, 0.0, 960.0],
        [0.0, 1400.0, 540.0],
        [0.0, 0.0, 1.0]]
    distortion_model: rational_polynomial   # D: k1 k2 p1 p2 k3 k4 k5 k6
    D: [0.12, -0.05, 0.0, 0.0, 0.0, 0.45, -0.02, 0.0]
    pose:
      world_to_camera:                 # camera centre (-1.5, 2.6, 2.2), looking at (0, 0, 1)
        rvec: [0.617036, -2.304288, 1.5604]
        t: [0.0, 0.928548, 3.603859]
  cam_ceiling_fisheye:
    frame_id: cam_ceiling_optical_frame
    image_size: [1024, 1024]
    K: [[330.0, 0.0, 512.0],
        [0.0, 330.0, 512.0],
        [0.0, 0.0, 1.0]]
    distortion_model: equidistant      # D: k1 k2 k3 k4 (OpenCV fisheye)
    D: [0.02, -0.005, 0.001, 0.0]
    pose:
      look_at:
        eye: [-1.5, -2.5, 2.8]
        target: [0.0, 0.0, 0.8]
        roll_deg: 0.0
