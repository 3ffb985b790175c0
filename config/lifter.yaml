# Parameters of lifter_node (ros2 run rumpl_ros lifter_node --ros-args --params-file config/lifter.yaml).
# Every parameter, its type and its description: `lifter_node --help`, or rumpl_ros/node_settings.py.
# Unknown or inconsistent parameters stop the node at start-up with a message naming them.
lifter_node:
  ros__parameters:
    # Camera names; each has its own block below.
    cameras: [cam_front, cam_left, cam_ceiling_fisheye]
    world_frame: world                  # the calibration's world and the output skeletons' frame (metres, any axes)
    world_up: auto                      # 'auto' (rig, then the people seen) or 'x,y,z' in world_frame, e.g. '0,0,1'
    # Rig calibration with intrinsics and extrinsics per camera name (native YAML,
    # Pose2Sim/anipose TOML or OpenCV YAML; see docs/geometry.md). '' if camera_info + TF give them.
    calibration_file: cameras.example.yaml   # relative to this file, absolute, or package://rumpl_ros/config/...
    extrinsics_source: calibration      # 'calibration' or 'tf' (needs tf2_ros)
    sync:
      slop_s: 0.015                     # max header.stamp spread inside one set (keep < half the frame period)
      deadline_s: 0.1                   # wait this long (stamp time) for missing cameras, then emit a partial set
      min_views: 2                      # fewest cameras that must see a person
      max_queue: 32                     # pending messages kept per camera
      jump_back_s: 0.5                  # a stamp this far back (bag loop, clock reset) is a time jump
      jump_forward_s: 10.0              # a stamp this far ahead of the others is a time jump
      poll_period_s: 0.01
    model_path: ""                      # '' = shipped model (resource/models/rumpl_default.ts)
    torch_threads: 1
    lifter_backend: auto                # 'auto' (ONNX Runtime, else TorchScript), 'onnxruntime', 'torchscript'
    lifter_preprocessing: auto          # 'auto' (C kernels where built, else numpy), 'native', 'numpy'
    min_joint_confidence: 0.05
    image_margin_px: 50.0
    max_detections_per_camera: 20       # most confident detections kept per message; the rest dropped and counted
    max_detections_per_set: 80          # all cameras of a set together at most (bounds the association's work)
    keypoints_qos: sensor_data          # 'sensor_data' (best effort) or 'reliable'
    queue_depth: 10
    output:
      skeletons_topic: ~/skeletons      # sensor_msgs/PointCloud2: x, y, z, confidence, person, joint
                                        # (+ sigma_m, cov_* with a model that predicts uncertainty)
      markers_topic: ~/markers          # visualization_msgs/MarkerArray for RViz ('' = off)
      yolo_topic: ""                    # yolo_msgs/DetectionArray with keypoints3d ('' = off)
      marker_lifetime_s: 0.25
      marker_size_by_sigma: 0.0         # k > 0: a translucent sphere of diameter 2 k sigma_m per joint (0 = off)
    diagnostics_period_s: 1.0
    tf:                                 # TF output (needs tf2_msgs: ROS 2's, not on PyPI; without it a warning)
      publish_cameras: true             # the rig on /tf_static: world_frame -> each camera's optical frame
      publish_bodies: false             # body_<track id> on /tf per tracked person (needs tracking.enabled)
      body_frame_prefix: body_
    multi_person:
      enabled: false                    # true: lift everyone (cross-view association; docs/multi-person.md);
                                        # false: only the person seen by the most cameras, then the most confident
      max_people: 20                    # people lifted per set at most; the rest counted
      max_ray_distance_m: 0.15          # gate on the median distance of corresponding joint rays, metres
      track_hint_bonus_m: 0.02          # ranking bonus for detector track ids grouped in the previous set
      ghost_check: true                 # reject two-view people of implausible size (two-view ghosts)
      floor_check: false                # also reject two-view people with no ankle near the floor (z up)
      floor_z_m: 0.0                    # floor height for floor_check, metres (world frame)
    tracking:
      enabled: false                    # true: stable person ids (3D tracks); needed with multi_person
      max_distance_m: 0.3               # gate: mean joint distance to the predicted track, metres
      gate_growth_mps: 0.5              # gate widening while a track is unmatched, m/s
      min_hits: 3                       # consecutive sets before a new track gets an id
      max_misses: 30                    # consecutive missed sets before a track dies
      max_coast_s: 1.0                  # unmatched longer than this: the track dies, seconds
    single_view:                        # people only one camera sees (with tracking.enabled; docs/multi-person.md)
      enabled: true                     # lift them: depth from their track, else a body-size prior; views = 1
      max_ray_distance_m: 0.3           # gate: median distance of a track's joints to the detection's rays, m
      min_keypoints: 5                  # keypoints a one-camera detection needs
      confidence_scale: 0.3             # their joint confidence: this times the detector's
    smoothing:
      enabled: false                    # One-Euro filter of tracked joints
      min_cutoff_hz: 1.0
      beta: 1.5
      d_cutoff_hz: 1.0
    # Each camera's keypoints format: keypoints_cloud (sensor_msgs/PointCloud2, the node's structured 2D layout
    # in pixels; docs/messages.md) runs with what `make install` / requirements.txt installs. yolo (yolo_ros
    # yolo_msgs/DetectionArray) needs yolo_msgs and hri_skeleton2d (ROS4HRI hri_msgs/Skeleton2D) needs hri_msgs,
    # both built from source (not on PyPI); a camera in a format whose messages are missing stops the node.
    cam_front:
      keypoints_topic: /cam_front/keypoints
      format: keypoints_cloud           # keypoints_cloud | yolo | hri_skeleton2d
      camera_info_topic: ""             # '' = intrinsics from calibration_file
      calibration_name: cam_front       # entry in calibration_file
    cam_left:
      keypoints_topic: /cam_left/keypoints
      format: keypoints_cloud
      camera_info_topic: /cam_left/camera_info
    cam_ceiling_fisheye:
      keypoints_topic: /cam_ceiling/keypoints
      format: keypoints_cloud
    # A yolo_ros camera instead (needs yolo_msgs): its pose detections' keypoints, e.g.
    # cam_front:
    #   keypoints_topic: /cam_front/yolo/detections
    #   format: yolo
    #   camera_info_topic: /cam_front/camera_info
    #   calibration_name: cam_front
