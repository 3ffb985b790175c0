# lifter_node parameters for the shipped demo bag (resource/bags/demo.mcap: 4 cameras, one person).
#   ros2 launch rumpl_ros demo.launch.py            (plays the bag in a loop, starts the node and RViz)
# or by hand:  rumpl play resource/bags/demo.mcap --loop   and
#   ros2 run rumpl_ros lifter_node --ros-args --params-file config/demo.yaml
# Intrinsics come from each camera's camera_info, extrinsics from /tf_static (world -> camN_optical_frame),
# both published by `rumpl play` from the bag, so no calibration file is needed (extrinsics_source: tf needs tf2_ros).
lifter_node:
  ros__parameters:
    cameras: [cam0, cam1, cam2, cam3]
    world_frame: world
    world_up: "0,0,1"                   # the demo bag's world is z up
    calibration_file: ""
    extrinsics_source: tf
    keypoints_qos: reliable
    cam0:
      keypoints_topic: /cam0/keypoints
      format: keypoints_cloud
      camera_info_topic: /cam0/camera_info
    cam1:
      keypoints_topic: /cam1/keypoints
      format: keypoints_cloud
      camera_info_topic: /cam1/camera_info
    cam2:
      keypoints_topic: /cam2/keypoints
      format: keypoints_cloud
      camera_info_topic: /cam2/camera_info
    cam3:
      keypoints_topic: /cam3/keypoints
      format: keypoints_cloud
      camera_info_topic: /cam3/camera_info
