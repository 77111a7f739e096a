# Parameters of the skobj_ros mask_centers node (defaults; see docs/masks.md).
# Use: ros2 run skobj_ros mask_centers --ros-args --params-file config/mask_centers.yaml
mask_centers:
  ros__parameters:
    qos: reliable               # reliable | sensor_data (best effort: needs a large-data transport)
    qos_depth: 2
    object_classes: []          # empty = the 7 IKEA ASM classes, in class_id order
    keep_classes: []            # empty = publish every class
    min_area: 50                # pixels
    default_score: 1.0          # without a paired mask_scores image
    output_width: 0             # 0 = the mask's size (set both for a downscaled mask)
    output_height: 0
    max_objects: 256
    score_timeout_sec: 0.2
    diagnostics_period_sec: 1.0
