# Parameters of the skobj_ros recognizer (defaults; see README "Parameters").
# Use: ros2 run skobj_ros recognizer --ros-args --params-file config/recognizer.yaml
# "/**" applies to the node whatever it is renamed to (__node:=...).
/**:
  ros__parameters:
    autostart: true             # false: wait unconfigured for lifecycle transitions
    model_path: ""              # empty = bundled default model (models/pc3d_synth.safetensors)
    backend: auto               # auto | eager | fp32 | bf16 | onnxruntime | openvino | int8
    allow_int8: true            # auto may pick the checkpoint's .int8.onnx (agreement >= 99 %)
    num_threads: 0              # torch threads, 0 = one per core
    warmup: true
    qos: sensor_data            # sensor_data (best effort) | reliable
    qos_depth: 100
    window_sec: 1.5
    stride_sec: 0.25
    early_cut: true             # live: a window goes out when its last frame is in
    min_frames: 8
    min_window_fill: 0.9        # first label after a start or reset waits for 90 % of a window
    sync_slop: 0.05
    object_mode: ""             # "" = the model's | all | most_relevant
    object_score_threshold: 0.1
    keypoint_score_threshold: 0.3 # joints below are missing (0 for OpenPose-style score-0 output)
    object_timeout_sec: 1.0
    input_warn_sec: 5.0         # no input for this long: WARN naming the nearest published topics
    image_width: 1920
    image_height: 1080
    max_persons: 8
    person_selection: worker    # worker (at the parts) | all | active (IKEA ASM's) | auto (the model's)
    smoothing_windows: 3        # action is decided over the last k windows; 1 = raw labels
    smoothing_mode: task        # task (filter through the task model) | agree (newest k agree) | mean
    switch_score: 0.6           # agree: a window this sure of a new class switches at once; 1 = off
    evidence_weight: 3.0        # task: exponent on window probabilities (higher = quicker)
    switch_ratio: 1.5           # task: switch when the new belief is 1.5x the current one
    switch_margin: 5.0          # task: ...and 5x every other class's; 1 = off
    task_model_path: ''         # task: fit-task-model JSON; '' = the model's NAME.task.json
    min_score: 0.0              # smoothed top-1 below this -> unknown_label; 0 = off
    unknown_label: unknown
    expected_classes: []        # checkpoint must have these action classes; [] = any
    expected_object_classes: [] # checkpoint must have these object classes; [] = any
    max_stamp_ahead_sec: 60.0   # reject stamps further ahead of the node clock; 0 = off
    debug_image: false          # publish debug_image (bgr8) while someone subscribes
    cameras: []                 # camera namespaces, e.g. [top, front, side]; [] = one stream
    diagnostics_period_sec: 1.0 # /diagnostics period, steady clock
