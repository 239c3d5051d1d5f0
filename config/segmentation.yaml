# Parameters of the `segmentation` node (ROS 2 params format). Every key mirrors a field of
# splatblox_ros.core.segmentation.SegmentationConfig (or the node's own SegmentationNodeParams);
# a bad value fails at start-up naming the parameter. Run with:
#   ros2 run splatblox_ros segmentation --ros-args --params-file config/segmentation.yaml
segmentation:
  ros__parameters:
    # --- node ---
    image_transport: auto            # auto (subscribe to camera/image_raw and camera/image_raw/compressed, use the first that delivers) | raw (Image only) | compressed (CompressedImage only)
    overlay_alpha: 0.5               # [-] weight of the class colour in traversability/overlay (computed only while subscribed), in [0, 1]

    # --- core ---
    backend: color                   # color (weight-free colour rules: a DEGRADED mode, runs anywhere) | clipseg (CLIPSeg prompts, the paper's method; needs clipseg.model_path)
    prompt_set: default              # default (14 prompts) | fast (the paper's 4-prompt preset, about 35% faster on a GPU)
    min_score: 0.3                   # [-] CLIPSeg probability below which no prompt fits: class 255, cost NaN; in [0, 1)

    classes:                         # cost classes, cheapest first (AMCO scheme + obstacles); class id = position in the list
      names: [stable, granular, poor_foothold, high_resistance, obstacle]  # class names (unique, at most 255; 'unknown' is reserved)
      costs: [0.0, 0.25, 0.5, 0.75, 1.0]                                  # [-] traversability cost per class, in [0, 1]

    default:                         # the paper's 14 prompts; classes[i] is the cost class of prompts[i]
      prompts: [concrete, pavement, asphalt road, sand, gravel, dirt, rocks, tall grass, vines, shrubs, tree, dense bush, wall, person]  # CLIPSeg text prompts
      classes: [stable, stable, stable, granular, granular, granular, poor_foothold, high_resistance, high_resistance, high_resistance, obstacle, obstacle, obstacle, obstacle]  # cost class per prompt

    fast:                            # the paper's 4-prompt fast preset ('bush' is pliable here; rigid obstacles come from the LiDAR)
      prompts: [concrete, grass, bush, dirt]                       # CLIPSeg text prompts
      classes: [stable, high_resistance, high_resistance, granular]  # cost class per prompt

    clipseg:
      model_path: "~/.cache/splatblox_ros/clipseg-rd64-refined"  # folder with a saved CLIPSegForImageSegmentation + processor (get it: huggingface-cli download CIDAS/clipseg-rd64-refined --local-dir <folder>), or a hub id
      device: cpu                    # cpu | cuda | cuda:N
      half: false                    # float16 inference (cuda only)
      input_size: 352                # [px] side of the square image the model sees (352 for rd64-refined; a multiple of the patch size 16)
      num_threads: 0                 # torch and ONNX Runtime CPU threads; 0 keeps their default
      runtime: auto                  # auto (onnx_int8 on cpu, eager on cuda) | eager (transformers in torch) | onnx (ONNX Runtime float32, cpu) | onnx_int8 (ONNX Runtime, int8 in the ViT's attention projections and deepest MLPs, cpu: the fastest, passes the agreement test on random weights); the onnx runtimes export on first use and cache next to model_path

    color:                           # ordered rules, the first that holds gives the class; one column per rule
      # tuned on the simulator's palette (splatblox_ros/sim/classes.py); re-tune for a real camera
      rule_names:   [sky, foliage, shade, grey_wall, lawn, grass, soil, gravel, pavement]                                          # rule labels
      rule_classes: [unknown, obstacle, obstacle, obstacle, granular, high_resistance, granular, poor_foothold, stable]           # cost class per rule (or unknown)
      hue_min:      [190.0, 110.0, 0.0, 0.0, 84.0, 55.0, 10.0, 0.0, 0.0]          # [deg] lower hue bound, in [0, 360]; hue_min > hue_max wraps around 360
      hue_max:      [250.0, 200.0, 360.0, 360.0, 110.0, 110.0, 55.0, 360.0, 360.0] # [deg] upper hue bound, in [0, 360]
      sat_min:      [0.1, 0.2, 0.0, 0.0, 0.35, 0.0, 0.2, 0.0, 0.0]                # [-] lower HSV saturation bound, in [0, 1]
      sat_max:      [0.7, 1.0, 1.0, 0.15, 1.0, 1.0, 1.0, 0.2, 0.2]                # [-] upper HSV saturation bound, in [0, 1]
      val_min:      [0.7, 0.0, 0.0, 0.0, 0.45, 0.0, 0.0, 0.0, 0.0]                # [-] lower HSV value (brightness) bound, in [0, 1]
      val_max:      [1.0, 1.0, 0.32, 0.44, 1.0, 1.0, 1.0, 1.0, 1.0]               # [-] upper HSV value bound, in [0, 1]
      exg_min:      [-1.0, 0.03, -1.0, -1.0, -1.0, 0.12, -1.0, -1.0, -1.0]        # [-] lower excess-green 2g-r-b (chromaticity) bound, in [-1, 2]
      exg_max:      [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]                 # [-] upper excess-green bound, in [-1, 2]
      texture_min:  [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.04, 0.0]                # [-] lower local std-dev of brightness, in [0, 1]
      texture_max:  [1.0, 1.0, 1.0, 1.0, 0.032, 1.0, 1.0, 1.0, 1.0]               # [-] upper local std-dev of brightness, in [0, 1]
      texture_window: 7              # [px] odd box size of the texture measure
      default_class: unknown         # class of pixels no rule takes (a class name or unknown)
      # Confidence (docs/segmentation.md): distance to the nearest class change, in these margins, capped at 1,
      # times rule_confidence; below min_confidence a pixel is unknown (NaN cost) and the fusion uses the LiDAR there
      rule_confidence: [1.0, 1.0, 0.4, 0.4, 1.0, 1.0, 1.0, 1.0, 1.0]                # [0, 1] per rule: most confidence its pixels get (shade, grey_wall: darkness alone, never sure)
      margin_hue: 5.0                # [deg] (0, 180] hue distance inside a rule's range for full confidence
      margin_sat: 0.03               # [-] (0, 1] same for saturation
      margin_val: 0.05               # [-] (0, 1] same for value (brightness)
      margin_exg: 0.02               # [-] (0, 3] same for excess green
      margin_texture: 0.005          # [-] (0, 1] same for texture
      min_confidence: 0.5            # [0, 1] pixels less confident than this are unknown (0: never)
