# Offline pre-labelling in lockstep: `latte-ros prelabel SOURCE --out DIR` fills in source,
# out_dir, model_path (and, when resuming, start and first_track_id). Run it by hand with
# `latte-ros launch launch_scripts/prelabel.yaml` after setting those below.
dds_profile: fastdds_large_clouds.xml
nodes:
  - name: player
    executable: latte-ros-player
    ends_run: true
    parameters:
      source: synthetic
      mode: lockstep
      lockstep_peers: 1            # the label_recorder acknowledges every frame
      lockstep_window: 3           # frames in flight: each stage works while the next one does
      wait_timeout_s: 120.0
      # start only when every stage listens (frame 0 must reach all of them)
      ready_topics: [/latte/points:ground_segmentation, /latte/points/nonground:image_fusion,
                     /latte/points/nonground:box_tracker, /latte/fusion/proposals:box_tracker,
                     /latte/odom:box_tracker,
                     /latte/tracker/boxes:label_recorder, /latte/points/labeled:label_recorder]
  - name: ground_segmentation
    executable: latte-ros-ground-segmentation
  - name: image_fusion
    executable: latte-ros-image-fusion
    parameters:
      model_path: ""               # empty: fusion is off (proposals stay empty)
      model_ahead: true            # the model runs on each image as it comes (the player's: one per cloud)
  - name: box_tracker
    executable: latte-ros-box-tracker
    parameters:
      step_topic: /latte/fusion/proposals   # one tracker step per frame, when its proposals arrive
      odom_topic: /latte/odom      # the player's LiDAR poses, when the source has them: world-frame tracks
      refit: true
      min_hits: 2                  # a one-frame proposal is not a label (most false ones are)
      max_coast_s: 0.5
  - name: label_recorder
    executable: latte-ros-label-recorder
    parameters:
      out_dir: latte_out
      label_topic: /latte/tracker/boxes
      ack_requires: [/latte/tracker/boxes, /latte/points/labeled]
