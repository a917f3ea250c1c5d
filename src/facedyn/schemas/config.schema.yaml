$schema: "https://json-schema.org/draft/2020-12/schema"
title: facedyn experiment configuration
description: >
  Experiment facts only (clips, feature parameters, orders, seeds, sweep grids). Threads,
  partitions and output folders belong to profiles/, never here. Every key is listed; a key
  that is not listed is an error.
type: object
additionalProperties: false
properties:
  dataset:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    description: Name of the experiment; dataset-level outputs go to results/{dataset}/.
    default: demo_half
  clips:
    type: string
    description: Path of the clip table (TSV, see workflow/schemas/clips.schema.yaml), relative to the working directory.
    default: config/clips.tsv
  clips_root:
    type: [string, "null"]
    description: Folder that relative video/audio paths of the clip table are relative to (null = the working directory).
    default: null
  datasets:
    type: array
    description: >
      Several datasets in one run (e.g. one per speaker). Each entry names its own clip table,
      clips_root and split and may override keys of the tracking, audio, model, synthesis,
      evaluate and sweep sections below (which then hold what the datasets share). Each
      dataset gets its own tracking reference, model, tests and sweep under results/{name}/,
      and results/summary/ compares the methods across them. Empty = one dataset, named by
      the top-level dataset, clips and clips_root keys (which are not used otherwise).
    default: []
    items:
      type: object
      additionalProperties: false
      required: [name, clips]
      properties:
        name:
          type: string
          pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
          description: Name of the dataset; its outputs go to results/{name}/ (not 'summary', which holds the cross-dataset summary).
        clips:
          type: string
          description: Path of the dataset's clip table (TSV), relative to the working directory.
        clips_root:
          type: [string, "null"]
          description: Folder that relative paths of this clip table are relative to (null = the working directory).
          default: null
        split:
          type: object
          description: Overrides of the split section for this dataset (same keys, checked after merging).
          default: {}
        tracking:
          type: object
          description: Overrides of the tracking section for this dataset (same keys, checked after merging).
          default: {}
        audio:
          type: object
          description: Overrides of the audio section for this dataset (same keys, checked after merging).
          default: {}
        model:
          type: object
          description: Overrides of the model section for this dataset (same keys, checked after merging).
          default: {}
        synthesis:
          type: object
          description: Overrides of the synthesis section for this dataset (same keys, checked after merging).
          default: {}
        evaluate:
          type: object
          description: Overrides of the evaluate section for this dataset (same keys, checked after merging).
          default: {}
        sweep:
          type: object
          description: Overrides of the sweep section for this dataset (same keys, checked after merging).
          default: {}
  demo:
    type: object
    description: The synthetic demo clip (rule demo_clip), written to data/demo/.
    additionalProperties: false
    default: {}
    properties:
      seed:
        type: integer
        minimum: 0
        description: Seed of the demo clip (picture texture, speech, motion).
        default: 0
      seconds:
        type: number
        minimum: 1
        maximum: 600
        description: Duration of the demo clip in seconds (60 fps).
        default: 10
  jobs:
    type: object
    description: >-
      How the per-clip work is cut into jobs (the whole run; not per dataset). A job's
      start-up (Python and its imports, and under SLURM its own sbatch submission) costs more
      than tracking or scoring one short clip, so each job takes a batch of clips.
    additionalProperties: false
    default: {}
    properties:
      track_clips:
        type: integer
        minimum: 1
        description: >-
          Clips tracked per job (rule track; the reference clip, the first of the table, is
          tracked alone first, as the others reuse its point set).
        default: 30
      test_clips:
        type: integer
        minimum: 1
        description: >-
          Test clips per job of the per-test-clip rules (synthesize, render, evaluate,
          error_figures, speech_figure).
        default: 10
      sweep_points:
        type: integer
        minimum: 1
        description: >-
          Grid points fitted per job of the sweep, among the points of one speech feature set
          and input dimension (they share the training clips, read once). 1 runs every point
          as its own job, side by side on a cluster, right where a fit takes minutes (GRID);
          raise it where a point's fit takes seconds, about a job's start-up (the demo clip).
        default: 1
  tracking:
    type: object
    description: Lower-face point tracking (Shi-Tomasi + pyramidal Lucas-Kanade on a point mesh).
    additionalProperties: false
    default: {}
    properties:
      max_points:
        type: integer
        minimum: 3
        maximum: 2000
        description: Points detected on the reference frame.
        default: 200
      min_points:
        type: integer
        minimum: 3
        maximum: 2000
        description: Fewest usable points (filled in at most max_fill_fraction of their samples) a clip must keep, else the run stops.
        default: 50
      quality_level:
        type: [number, "null"]
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        description: Shi-Tomasi quality level; null = the strongest of 0.01, 0.003, 0.001 that gives max_points.
        default: null
      min_distance:
        type: [number, "null"]
        minimum: 1
        maximum: 100
        description: Minimum distance between detected points in pixels; null = from the mask area and max_points.
        default: null
      block_size:
        type: [integer, "null"]
        minimum: 3
        maximum: 31
        description: Shi-Tomasi neighbourhood in pixels; null = 3 % of the face size.
        default: null
      win_size:
        type: [integer, "null"]
        minimum: 3
        maximum: 101
        description: Lucas-Kanade window of the frame-to-frame step in pixels; null = 8.5 % of the face size.
        default: null
      refine_win_size:
        type: [integer, "null"]
        minimum: 3
        maximum: 101
        description: Lucas-Kanade window of the drift correction against the templates; null = 4.5 % of the face size.
        default: null
      max_level:
        type: integer
        minimum: 0
        maximum: 6
        description: Pyramid levels of Lucas-Kanade (0 = no pyramid).
        default: 3
      fb_threshold:
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 20
        description: Largest forward-backward error (pixels) of a measured sample; null = 0.4 % of the face size.
        default: null
      ncc_threshold:
        type: number
        minimum: 0
        maximum: 1
        description: Smallest normalised cross-correlation with the point's patch for a sample to count as measured.
        default: 0.6
      mask:
        enum: [auto, polygon, image]
        description: Lower-face mask found automatically (landmarks, else the Haar face box), a polygon, or a mask image.
        default: auto
      landmarks:
        enum: [auto, "on", "off"]
        description: Use the facial-landmark detector (make landmarks-install) when installed (auto), always (on) or never (off).
        default: auto
      face_fraction:
        type: array
        items: {type: number, minimum: -1, maximum: 2}
        minItems: 4
        maxItems: 4
        description: Top, bottom, left, right of the Haar mask as fractions of the detected face box.
        default: [0.55, 1.05, 0.15, 0.85]
      polygon:
        type: [array, "null"]
        items:
          type: array
          items: {type: number}
          minItems: 2
          maxItems: 2
        minItems: 3
        description: Mask polygon [[x, y], ...] in pixels of the reference frame (mask = polygon).
        default: null
      mask_image:
        type: [string, "null"]
        description: Path of a mask image, non-zero inside the lower face (mask = image).
        default: null
      stabilize:
        enum: [none, similarity]
        description: Remove a per-frame similarity transform (head motion) before modelling.
        default: similarity
      refine_max_shift:
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 50
        description: A drift correction moving a point farther than this (pixels) is disputed; null = 0.9 % of the face size.
        default: null
      max_fill_fraction:
        type: number
        minimum: 0
        maximum: 1
        description: A point filled from its mesh neighbours in more than this fraction of its samples is not used by the model.
        default: 0.5
      cut_fraction:
        type: number
        minimum: 0
        maximum: 1
        description: Below this fraction of measured points the point set is registered again (jump cut), else the segment ends.
        default: 0.5
      min_segment:
        type: integer
        minimum: 1
        description: Tracked segments shorter than this many frames are discarded.
        default: 2
      refine_every:
        type: integer
        minimum: 1
        maximum: 1000000000
        description: Refine every this many frames against the templates (1 = every frame).
        default: 1
      refine_levels:
        type: integer
        minimum: 0
        maximum: 6
        description: Pyramid levels of the refinement (it starts at the chained estimate).
        default: 0
  audio:
    type: object
    description: Per-frame speech features (periodogram, PCA to u(t)).
    additionalProperties: false
    default: {}
    properties:
      window_ms:
        type: number
        minimum: 5
        maximum: 500
        description: Length of the Hann window centred on each video frame, milliseconds.
        default: 40.0
      n_coeffs:
        type: integer
        minimum: 8
        maximum: 4096
        description: Periodogram coefficients per frame (the paper uses 256).
        default: 256
      log_power:
        type: boolean
        description: Use log power instead of power (chosen by measurement, see facedyn.speech.features).
        default: true
      u_dim:
        type: integer
        minimum: 1
        maximum: 64
        description: Dimension k of the speech input u(t) after PCA (the paper uses 4).
        default: 4
      lead_ms:
        type: [number, "null"]
        minimum: -1000
        maximum: 1000
        description: Look-ahead of the speech in ms (u(t) from audio at t + lead, in identification and synthesis); null chooses it from 0 to max_lead_ms together with the horizon and n_det by leave-clips-out cross-validation of the deterministic simulation (facedyn.identify.lookahead).
        default: null
      max_lead_ms:
        type: number
        minimum: 0
        maximum: 1000
        description: Largest look-ahead the cross-validation tries, ms (candidates in whole frames from 0, at most 11).
        default: 400.0
      features:
        enum: [periodogram, logmel, mfcc]
        description: "What the PCA reduces to u(t): periodogram (the paper's n_coeffs bands), logmel (n_mels log-mel bands of the same window) or mfcc (n_mfcc cepstra of those bands with deltas and delta-deltas)."
        default: periodogram
      n_mels:
        type: integer
        minimum: 4
        maximum: 128
        description: Mel bands of the logmel and mfcc features (HTK mel scale, 20 Hz - 8 kHz).
        default: 40
      n_mfcc:
        type: integer
        minimum: 1
        maximum: 64
        description: Cepstra kept by the mfcc features (at most n_mels); each comes with its delta and delta-delta.
        default: 13
  split:
    type: object
    description: Train/test split for cross-validation.
    additionalProperties: false
    default: {}
    properties:
      kind:
        enum: [half, clips]
        description: "half: the first part of each clip trains, the rest is the novel test input; clips: the clip table's role column names training and test clips."
        default: half
      train_fraction:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        description: Fraction of frames used for training with kind = half.
        default: 0.5
  model:
    type: object
    description: Identification (decoupled subspace ID, eq. 3) and the shape model (eq. 2).
    additionalProperties: false
    default: {}
    properties:
      n_det:
        type: [integer, "null"]
        minimum: 0
        maximum: 40
        description: Order of the deterministic (speech-driven) subsystem; null = automatic (leave-clips-out cross-validation with several clips, BIC with one).
        default: null
      n_stoch:
        type: [integer, "null"]
        minimum: 0
        maximum: 40
        description: Order of the stochastic subsystem; null chooses it like n_det.
        default: null
      horizon:
        type: [integer, "null"]
        minimum: 2
        maximum: 60
        description: Block rows of the subspace method (past and future horizon); null = chosen among 0.2, 0.4, 0.8 s ... up to horizon_seconds (those the data support) with the look-ahead and n_det by leave-clips-out cross-validation.
        default: null
      horizon_seconds:
        type: number
        exclusiveMinimum: 0
        maximum: 10
        description: Longest horizon the cross-validation tries, in seconds (0.8 s is 20 frames at 25 fps).
        default: 0.8
      method:
        enum: [paper, refined, oe, null]
        description: Identification method, paper (steps 1-5 of section 4.1), refined (+ prediction-error refinement of the whole model) or oe (+ output-error refinement of the deterministic subsystem, which minimises its simulation error); null = paper or oe, whichever simulates held-out training clips better (the same cross-validation as the look-ahead).
        default: null
      shape_components:
        type: [integer, "null"]
        minimum: 1
        maximum: 200
        description: Number kw of shape coordinates y(t); null chooses it by shape_variance.
        default: null
      shape_variance:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        description: Fraction of the training shape variance kept when shape_components is null.
        default: 0.99
      max_shape_components:
        type: [integer, "null"]
        minimum: 1
        maximum: 400
        description: Most shape coordinates the shape_variance rule keeps (real tracks also carry tracking noise).
        default: 20
      seed:
        type: integer
        minimum: 0
        description: Seed of FastICA (dynamic ICA of the innovations).
        default: 0
      jpeg_quality:
        type: integer
        minimum: 10
        maximum: 100
        description: JPEG quality of the training textures stored in the model.
        default: 90
      textures:
        type: boolean
        description: Store the training textures in the model (needed to render video; the sweep fits without).
        default: true
      max_textures:
        type: integer
        minimum: 1
        maximum: 100000
        description: Most training frames stored as textures (evenly spaced), which bounds the model file of a long recording.
        default: 1000
      filled_weight:
        type: number
        minimum: 0
        maximum: 1
        description: Weight of the filled samples in the shape model (1 = as measured, 0 = missing, fitted by EM).
        default: 1.0
      innovation_max_filled:
        type: number
        minimum: 0
        maximum: 1
        description: A frame with more than this fraction of its points filled is left out of the dynamic ICA and its densities (0 = any filled point).
        default: 0.0
      innovation_start_frames:
        type: [integer, "null"]
        minimum: 0
        description: First frames of each training sequence left out of the dynamic ICA while the predictor settles; null = the identified horizon.
        default: null
      innovation_outlier_threshold:
        type: [number, "null"]
        exclusiveMinimum: 0
        description: Innovations with a whitened channel beyond this many robust SDs (1.4826 MAD) of its median are left out of the dynamic ICA; null = keep them.
        default: 7.0
      det_initial:
        enum: [rest, fitted]
        description: "How cross-validation scores a held-out clip and synthesis starts the deterministic state: rest (as a test clip runs, state at rest for the first input, a typical training level) or fitted (the earlier protocol: the held-out clip's own offset, state from zero)."
        default: rest
      order_rule:
        enum: [min, one_se]
        description: The cross-validated order is the held-out minimum (min) or the smallest within one standard error of it (one_se).
        default: min
      from_sweep:
        type: boolean
        description: "Fit the final model with the sweep's choice (results/{dataset}/sweep/chosen.json): its speech features and u_dim replace the audio section's, its n_det and n_stoch this section's (an automatic choice stays automatic); the model's metadata records it. Needs a sweep grid."
        default: false
  synthesis:
    type: object
    description: Synthesis of the test part from its speech.
    additionalProperties: false
    default: {}
    properties:
      samples:
        type: integer
        minimum: 1
        maximum: 100
        description: Independent motions drawn for the sampled methods (full, gaussian); the shipped configs use 5.
        default: 1
      seed:
        type: integer
        minimum: 0
        description: Seed of the innovations drawn at synthesis.
        default: 0
      calibrated:
        type: boolean
        description: Start each sample from a drawn clip offset and a stationary stochastic state (false = typical offset and zero state, for ablations).
        default: true
  evaluate:
    type: object
    description: Cross-validation metrics and figures.
    additionalProperties: false
    default: {}
    properties:
      point:
        type: [integer, "null"]
        minimum: 0
        description: Point whose error over time is drawn (Fig. 3 right); null = index 100 when there are more than 100 points (as in the paper), else the mouth point that moves most.
        default: null
      sippy:
        type: boolean
        description: Add SIPPY's joint N4SID as a baseline when the bench extra is installed.
        default: true
      filmstrip_frames:
        type: integer
        minimum: 2
        maximum: 12
        description: Frames shown in the filmstrip (Fig. 4).
        default: 6
      samples:
        type: integer
        minimum: 1
        maximum: 200
        description: Motions drawn per test clip by every sampled method (the model's full and gaussian modes, every baseline's sampled version); the scoring rules want at least 20.
        default: 20
      block_seconds:
        type: number
        exclusiveMinimum: 0
        maximum: 60
        description: Length of the bootstrap units of a half split (blocks of the test part); a split into clips resamples the test clips.
        default: 1.0
      bootstrap:
        type: integer
        minimum: 100
        maximum: 100000
        description: Paired bootstrap resamples of every comparison with the paper's model.
        default: 2000
      bootstrap_seed:
        type: integer
        minimum: 0
        description: Seed of the bootstrap resampling (fixed, so reruns give identical intervals).
        default: 0
      cv_folds:
        type: integer
        minimum: 2
        maximum: 20
        description: Folds of the baselines' cross-validation (over training clips; over time blocks when there are fewer clips).
        default: 5
      variogram_points:
        type: [integer, "null"]
        minimum: 2
        description: Mouth points (those that move most in training) whose coordinate pairs the variogram score uses; null = every point (cost grows with its square).
        default: 24
      landmarks:
        enum: [auto, "on", "off"]
        description: "Inner-lip opening of the landmark detector on every test frame as an independent truth of the aperture: auto (when installed), on (required) or off."
        default: auto
  sweep:
    type: object
    description: Grids of the parameter sweep; each point (features, n_det, n_stoch, u_dim) is fitted and scored on its own (jobs.sweep_points of them per job). Empty lists switch the sweep off. The deterministic settings are chosen on criterion_deterministic, then n_stoch on criterion_stochastic (results/{dataset}/sweep/chosen.json; model.from_sweep fits the final model with them).
    additionalProperties: false
    default: {}
    properties:
      n_det:
        type: array
        items: {type: [integer, "null"], minimum: 0, maximum: 40}
        description: Deterministic orders to try; null = the automatic (cross-validated) order.
        default: []
      n_stoch:
        type: array
        items: {type: [integer, "null"], minimum: 0, maximum: 40}
        description: Stochastic orders to try; null = the automatic (cross-validated) order.
        default: []
      u_dim:
        type: array
        items: {type: integer, minimum: 1, maximum: 64}
        description: Speech input dimensions to try.
        default: []
      samples:
        type: integer
        minimum: 1
        maximum: 50
        description: Samples of the sampled modes per sweep point.
        default: 3
      features:
        type: array
        items: {enum: [periodogram, logmel, mfcc]}
        description: Speech features to try (each combination with the orders and u_dim is a grid point); empty = the audio section's features.
        default: []
      criterion_deterministic:
        enum: [deterministic_rmse_px, deterministic_aperture_corr]
        description: What the deterministic settings (speech features, u_dim, n_det) are chosen on, the deterministic mode on the validation part of the training data (never the test clips); deterministic_rmse_px is its rmse_px, the mean over the stochastic orders tried.
        default: deterministic_rmse_px
      criterion_stochastic:
        enum: [full_energy_score]
        description: What n_stoch is chosen on, the full model on the validation part, among the grid points of the chosen deterministic settings.
        default: full_energy_score
      validation_fraction:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        description: "Validation part of the training data: every round(1 / fraction)-th training clip (split into clips), or the last fraction of each clip's training frames (half split)."
        default: 0.2
