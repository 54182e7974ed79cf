$schema: "https://json-schema.org/draft/2020-12/schema"
title: data manifest
description: >
  Datasets the workflow reads, keyed by name. Relative roots are resolved against the
  directory of the manifest file. Results land in results/{dataset}/{sequence}/.
type: object
required: [datasets]
additionalProperties: false
properties:
  datasets:
    type: object
    minProperties: 1
    propertyNames:
      type: string
      pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
      description: dataset names are folder names (results/NAME/) - a letter or digit first, then letters, digits, _ . -
    additionalProperties:
      $ref: "#/$defs/dataset"
$defs:
  seqlist:
    type: array
    items:
      type: string
      pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
      description: sequence names are folder names (ROOT/SEQ/, results/DATASET/SEQ/) - a letter or digit first, then letters, digits, _ . -
  dataset:
    type: object
    required: [format, root, sequences, splits]
    additionalProperties: false
    if:
      properties: {format: {const: image_folder}}
    then:
      required: [intrinsics]
    else:
      required: [camera]
    properties:
      format:
        enum: [synthetic, kitti_odometry, kitti_raw, image_folder]
        description: on-disk layout of the dataset (image_folder - ROOT/SEQ/*.png or *.jpg of one calibrated camera)
      root:
        type: string
        minLength: 1
        description: dataset root (odometry - the folder holding sequences/ and poses/; raw - the folder holding the date folders)
      sequences:
        description: odometry sequence names ("07"), or raw drive names ("2011_09_26_drive_0001_sync")
        allOf:
          - $ref: "#/$defs/seqlist"
          - minItems: 1
      camera:
        type: string
        pattern: "^image_0?[0-3]$"
        description: the monocular input camera (odometry image_0..image_3, raw image_00..image_03)
      stereo_camera:
        type: string
        pattern: "^image_0?[0-3]$"
        description: optional rectified stereo partner of `camera`
      frames:
        type: array
        items: {type: integer, minimum: 0}
        minItems: 2
        maxItems: 2
        description: "[start, stop) frame indices kept from every sequence"
      segments:
        type: object
        description: >
          named frame ranges of the dataset's sequences, each a sequence of its own (listed in `sequences` and the
          splits by its name): {NAME: {sequence: "07", frames: [start, stop)}}. A segment in the test split must
          not share a frame with one that trains (held out in time); not with `frames` or format synthetic
        propertyNames: {type: string, pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"}
        additionalProperties:
          type: object
          additionalProperties: false
          required: [sequence, frames]
          properties:
            sequence: {type: string, pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"}
            frames:
              type: array
              items: {type: integer, minimum: 0}
              minItems: 2
              maxItems: 2
      splits:
        type: object
        additionalProperties: false
        description: sequences of each split; with split_files.test, train defaults to the sequences outside the test drives
        properties:
          train: {$ref: "#/$defs/seqlist"}
          val: {$ref: "#/$defs/seqlist"}
          test: {$ref: "#/$defs/seqlist"}
      split_files:
        type: object
        additionalProperties: false
        description: >
          kitti_raw only - split lists, each a path (relative to the manifest's folder) or the name of a list the
          project ships in preprocess/data/splits/kitti/ (test_files_eigen.txt, static_frames.txt)
        properties:
          test:
            type: string
            minLength: 1
            description: >
              images the workflow predicts and evaluates depth on (SfMLearner lines DATE/DRIVE/image_0N/data/F.png
              or monodepth2 lines DATE/DRIVE F l|r); their drives are held out of training
          static:
            type: string
            minLength: 1
            description: "frames where the car stands still ('DATE DRIVE FRAME' lines): no training snippet contains one"
      weak_pose_source:
        enum: [stereo, depth, mono]
        description: where the weak-pose stage takes 3D points from (default stereo if a stereo camera is given, else depth for synthetic, else mono)
      weak_pose_max_fallback_share:
        type: number
        minimum: 0
        maximum: 1
        description: the share of pairs the weak-pose stage may bridge by a fallback (constant velocity, a skipped pair) before it fails (default 0.1); raise it to accept a sequence whose weak poses are mostly extrapolated
      synthetic:
        $ref: "#/$defs/synthetic"
      cache:
        type: object
        additionalProperties: false
        description: >
          training size of this dataset's caches (build_cache's height and width, pixels), over the stage's
          default 128 x 416 (the paper's); the workflow config's cache settings override it
        properties:
          height: {type: integer, minimum: 16}
          width: {type: integer, minimum: 16}
      intrinsics:
        type: object
        additionalProperties: false
        required: [fx, fy, cx, cy]
        description: image_folder only - pinhole intrinsics in pixels of the images as stored
        properties:
          fx: {type: number, exclusiveMinimum: 0}
          fy: {type: number, exclusiveMinimum: 0}
          cx: {type: number}
          cy: {type: number}
      distortion:
        type: array
        items: {type: number}
        minItems: 4
        maxItems: 14
        description: "image_folder only - OpenCV distortion coefficients k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]] (4, 5, 8, 12 or 14 numbers)"
      poses:
        type: string
        minLength: 1
        description: "image_folder only - ground-truth file in each sequence folder (ROOT/SEQ/NAME), camera-to-world, one line per image in file order - KITTI (12 numbers) or TUM (t tx ty tz qx qy qz qw)"
  synthetic:
    type: object
    additionalProperties: false
    description: settings of the embedded driving-sequence generator (format synthetic only)
    properties:
      seed: {type: integer, minimum: 0, default: 0}
      width: {type: integer, minimum: 64, maximum: 4096, default: 832}
      height: {type: integer, minimum: 32, maximum: 2048, default: 256}
      num_frames: {type: integer, minimum: 3, maximum: 100000, default: 100}
      speed: {type: number, exclusiveMinimum: 0, maximum: 5, default: 1.0, description: "mean metres per frame (speed_profile constant)"}
      speed_profile:
        enum: [constant, driving]
        description: >
          (no schema default, so that older manifests keep their settings and renders; the generator's is
          constant) constant - about `speed` m/frame throughout, slower in turns; driving - from standstill, speeding up and
          braking (6 m/s^2 at 10 Hz), a cruise speed drawn up to max_speed, slowing for turns, and a stop with
          probability stop_probability, the car pitching with its acceleration
      max_speed: {type: number, exclusiveMinimum: 0, maximum: 5, description: "highest cruise speed, m/frame (speed_profile driving; 1.5 if not given)"}
      stop_probability: {type: number, minimum: 0, maximum: 1, description: "chance of a stop in the middle of a sequence (speed_profile driving; 0.3 if not given)"}
      camera_mount_deg:
        type: array
        items: {type: number, minimum: -10, maximum: 10}
        minItems: 2
        maxItems: 2
        description: "yaw and pitch of the camera to the car's heading, degrees (speed_profile driving; 0 0 if not given; KITTI's camera looks about 2 degrees off its direction of travel)"
      camera_ahead_m: {type: number, minimum: 0, maximum: 5, description: "the camera's distance in front of the rear axle, metres, which follows the lane: in a turn the camera also moves sideways (speed_profile driving; 0 if not given; a car's roof camera: about 1.5)"}
      alternate_turns: {type: boolean, description: "the first turn's direction drawn, the others alternating, so that every sequence with two turns turns both ways (false if not given)"}
      turn_radius_m:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 2
        maxItems: 2
        default: [18.0, 45.0]
        description: range of the turns' radii in metres (KITTI's junction turns are about 5-10 m)
      exposure_changes: {type: boolean, default: true}
      vignetting: {type: boolean, default: true}
      specular: {type: boolean, default: true}
      moving_objects: {type: boolean, default: true}
      occlusions: {type: boolean, default: true}
      noise_std: {type: number, minimum: 0, maximum: 0.2, default: 0.004, description: sensor noise, fraction of full scale}
