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
      wait_timeout_s: 120.0
      # start only when every stage listens: volatile topics do not replay, so a stage that
      # matched late would miss the first frames (a sensor driver, not the player, starts when it will)
      ready_topics: [/latte/points:ground_segmentation, /latte/points/nonground:image_fusion,
                     /latte/points/nonground:click_to_box, /latte/points/nonground:box_tracker,
                     /latte/fusion/proposals:box_tracker, /latte/odom:box_tracker,
                     /latte/player/frame:label_recorder,
                     /latte/tracker/boxes:label_recorder, /latte/points/labeled:label_recorder]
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
      # one step per frame, when its proposals come (they come after its cloud: a step on the
      # cloud would leave them older than the tracker, and ignored); "" with no image_fusion
      step_topic: /latte/fusion/proposals
      min_hits: 2                  # a one-frame proposal is not a label (most false ones are)
      max_coast_s: 0.5
      odom_topic: /latte/odom      # the player's LiDAR poses; live, your robot's odometry of the LiDAR
      # auto: the poses come from the scans (KISS-ICP) where the player plays a source without
      # them (launch decides); true: no odometry to read, from the scans; false: odom_topic's
      scan_odometry: auto
  - name: label_recorder
    executable: latte-ros-label-recorder
    parameters:
      out_dir: latte_live
