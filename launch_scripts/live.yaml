# Live annotation next to a sensor or a bag played at its rate: ground removal, fusion,
# click-to-box (RViz's Publish Point on /clicked_point) and the tracker; labels and an mcap
# bag are recorded as they come. Remap /latte/points, /latte/image, /latte/camera_info to
# your topics (remappings: {/latte/points: /velodyne_points}) or play a bag with the player.
dds_profile: fastdds_large_clouds.xml
nodes:
  - name: player
    executable: latte-ros-player
    ends_run: true
    parameters:
      source: synthetic
      mode: rate
      wait_for_subscribers: true
  - name: ground_segmentation
    executable: latte-ros-ground-segmentation
  - name: image_fusion
    executable: latte-ros-image-fusion
    parameters:
      model_path: ""
  - name: click_to_box
    executable: latte-ros-click-to-box
  - name: box_tracker
    executable: latte-ros-box-tracker
    parameters:
      odom_topic: /latte/odom      # the player's LiDAR poses; live, your robot's odometry of the LiDAR
  - name: label_recorder
    executable: latte-ros-label-recorder
    parameters:
      out_dir: latte_live
