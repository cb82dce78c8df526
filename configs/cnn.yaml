# The paper's pipeline: CornerdetNet corners (§3.1), RejectorNet + RecogNet quads (§3.2), on
# libtorch (docs/cnn.md); triangulation as in classic-shitomasi.yaml. scripts/demo runs this.
# Compare detectors by changing one line: corner_detector.plugin.
# Every option and its default: suitcap-run --list-plugins; docs/config.md.
corner_detector:
  plugin: cnn
  # model: "" is the shipped models/cornerdet/cornerdet.pt (installed as lib/suitcap/models/cornerdet.pt);
  # an absolute path or one relative to the working directory selects another file.
  sha256: d74c25ebaddb7ec0fa313d68d57d0a4634410afe33c384200351759e5509d978  # models/cornerdet/model.json
  # Chosen together with verify_threshold (below): low, so that the verifier decides the doubtful cells.
  threshold: 0.05  # models/cornerdet/cornerverify.json threshold_choice.detector_threshold
  refine: true
  threads: 1
  # CornerVerifyNet, a second look at the corners CornerdetNet scores below verify_below (docs/cnn.md "Verifier"):
  # the shipped models/cornerdet/cornerverify.pt (lib/suitcap/models/cornerverify.pt) on every corner, at the
  # threshold its JSON records: with CornerdetNet's threshold, the pair of the highest validation precision whose
  # recall stays within 0.05 % of CornerdetNet's alone at 0.2 (`python -m suitcap.cnn.verifier threshold`;
  # docs/cnn.md "Session 19"). verify_threshold: 0 turns it off.
  verify_threshold: 0.55  # models/cornerdet/cornerverify.json
  verifier_sha256: 20fa62affe51c8fb7f04e943788b49671c2a33eb3b0b62cfbb5c414b1502be7f
  verify_below: 1.0
candidate_quads:
  max_edge_px: 60
  # Wider than the paper's A.2 filters (45-135 degrees, edge ratio 2.5, contrast 15): foreshortened and blurred
  # code squares had no candidate at all. labelbench after the temporal stage 0.9358 -> 0.9381, the same 9 wrong ids,
  # 11 more scorer's wrong in 559 more labels, no wrong 3D point; the images' own labels 0.794 -> 0.808 (docs/cnn.md
  # "Session 26"; chosen on seeds 6001-6004 and 7001-7004 after two wider variants added wrong ids on labelbench).
  min_angle_deg: 40
  max_angle_deg: 140
  max_edge_ratio: 3.0
  min_contrast: 10
quad_classifier:
  plugin: cnn
  # rejector_model / recognet_model: "" are the shipped models/quadnets/*.pt (lib/suitcap/models/).
  rejector_sha256: 58448b5d88751f1b27a509d867bb695914b790b0f133f7a3933548b4f032ac67  # models/quadnets/rejector.json
  recognet_sha256: 69a82e1d6f555c25ccac4e989f3bc11e50c5b9adbaa6415a33b455600f07ed97  # models/quadnets/recognet.json
  min_upright: 0.5
  max_other: 0.5
  half_turn: true
  max_flipped: 0.5
  # Reads down to 0.3 and the valid squares RecogNet cannot read (report_unread) go to the labeling
  # stage, which keeps only what the suit's topology confirms (docs/cnn.md "Labeling by topology").
  min_code_confidence: 0.3
  report_unread: true
  batch: 64  # smaller network calls stay in cache (docs/cnn.md)
  threads: 1
labeling:
  # A read labels when another read agrees with it at a shared corner, or when it is >= 0.9 sure, or
  # when the labels around it confirm it; unread squares are labeled from their labeled corners (one is enough when the
  # rejector's orientation agrees up to a half turn). solo_confidence 0.9 (0.95 before session 25) with session 24's
  # three RecogNets: labelbench after the temporal stage 0.9243 -> 0.9274, the same 9 wrong ids, no wrong 3D point
  # (docs/cnn.md "Session 24"; chosen on seeds 6001-6004 and 7001-7004).
  seed_confidence: 0.3
  solo_confidence: 0.9
  infer_unread: true
  # A read whose code the suit does not have (RecogNet misread a valid square) goes on as an unread square instead of
  # being dropped (docs/cnn.md "Session 25"; labelbench after the temporal stage 0.9274 -> 0.9296, the same 9 wrong
  # ids, no wrong 3D point; chosen on seeds 6001-6004 and 7001-7004).
  infer_unknown_codes: true
  min_support: 1
  require_two_quads: false
  # A quad whose image is far from a parallelogram (|c0 + c2 - c1 - c3| > 0.25 of its mean side; 99.8 % of the
  # correct ones are below) has a corner in the wrong place, most often a false corner where an occluding contour
  # cuts the square: the labels only that quad gave are dropped (docs/cnn.md "Labeling by topology").
  max_skew: 0.25
  # Square completion: a square (white or black) with three labeled corners labels a detection at its fourth,
  # c_prev + c_next - c_opposite, within 0.08 of the side, alone within 0.7 of it and scoring >= 0.95; it reaches
  # corners whose two white squares are both cut by a silhouette (docs/cnn.md "Square completion").
  complete_tolerance: 0.08
  # A label only one quad gave, or square completion gave, is dropped where the image is not point symmetric about
  # the corner (rings around it correlate below 0 with their half turn): a false corner where an occluding contour
  # cuts the square's edge, which max_skew misses when the quad stays nearly square (docs/cnn.md "Session 13").
  min_symmetry: 0
  # A label is dropped where every labeling quad through its detection turns more than 12 degrees from the image's
  # white diagonal there: a quad that took a corner of the surface in front of an occluding contour for its own
  # hidden one (docs/cnn.md "Session 23"; labelbench: wrong ids after the temporal stage 15 -> 9, labeled fraction
  # 0.9248 -> 0.9243; chosen on seeds 6001-6004).
  max_axis_deg: 12
triangulator:
  plugin: ransac
# After each frame's triangulation, every 3D point says where its corner is in every camera: labels the other
# views contradict are dropped, and unlabeled detections at a point's projection take its id where the grid
# around them agrees and the surface faces the camera; the frame is then triangulated again. The checked labels
# go to frames/<f>.json `labels` (docs/cnn.md, "The multi-view label check"; labelbench, session 17's renders:
# labeled fraction 0.776 -> 0.889, wrong ids 38 -> 11). overrule drops a label no other camera confirms where a
# point of another id is seen (22 -> 11 wrong ids). On session 16's renders: drop_unverified: true also drops every
# label no other camera confirms (0.847, 2 wrong ids); complete_rounds: 3 adds square completion in 3D (0.893, 11
# wrong ids, 3% more 3D points).
multiview:
  enabled: true
  # Reading across cameras: a square read unsure in one camera (no read around it agreed) and read the same on the
  # same square in another (each corner within read_max_px of its two rays' meeting point) labels its corners, when
  # the frame's points confirm it: its ids' points where its corners meet, no other point there, and at least one
  # grid neighbour a side away (docs/cnn.md "Reading across cameras"; session 22: labeled fraction after the temporal
  # stage 0.904 -> 0.912 on labelbench, 0.912 -> 0.919 on new captures, seeds 7001-7004; wrong ids unchanged).
  read_across: true
  # Session 25: a code read in one camera also labels the matching unread square of another (read_unread), and after
  # the check each image's topology step runs again with the frame's labels as seeds (relabel): labelbench after the
  # temporal stage 0.9327 -> 0.9358, the same 9 wrong ids, one scorer's wrong fewer, 222 more 3D points, none wrong
  # (docs/cnn.md "Session 25"; chosen on seeds 6001-6004 and 7001-7004, where each alone gained under 0.1 points).
  read_unread: true
  relabel: true
  # An unlabeled detection at a point's projection takes its id when one grid neighbour (of 2 before session 22)
  # projects onto a detection at the same offset: labeled fraction after the temporal stage 0.912 -> 0.925 on
  # labelbench, 0.919 -> 0.934 on new captures (seeds 7001-7004), the same wrong ids, 0.5-1.1 % of the labels added
  # the scorer's wrong (right ids on corners the truth calls hidden; docs/cnn.md "Reading across cameras").
  min_neighbours: 1
  # The surface through the point and its triangulated grid neighbours must face the camera with cos >= min_cos (0.2
  # before session 25; the studio's own visibility is the mesh normal's cos >= 0.25, and the plane through the
  # neighbours tilts from it at silhouettes): labelbench after the temporal stage 0.9296 -> 0.9327, the same 9 wrong
  # ids, 17 more scorer's wrong in 3,141 more labels, no wrong 3D point (docs/cnn.md "Session 25"; chosen on seeds
  # 6001-6004 and 7001-7004; 0 gains 0.04-0.08 points more at 1.8 % of the added labels wrong on the new captures).
  min_cos: 0.1
  overrule: true
  drop_unverified: false
  complete_rounds: 0
# Then labels are carried between frames: a corner with a point in a frame up to `window` away but none in this one
# is predicted by the rigid motion of its neighbours, found in the images (search_px) and triangulated (max_px);
# the multi-view check then runs again with the new points; and a camera that labeled a corner in those frames
# labels the detection at its point's projection here (same_camera_px). Results: temporal/<f>.json, and the C3D
# takes their points (docs/cnn.md "Temporal label propagation"; labelbench, session 21: labeled fraction 0.888 ->
# 0.904, wrong ids 6 -> 5, 3% more 3D points, none wrong; thresholds chosen on other captures, seeds 6001-6004).
temporal:
  enabled: true
  window: 2
  search_px: 1.0
  max_px: 0.5
  same_camera_px: 0.5
inpainter:
  plugin: none
image:
  bayer: none
run:
  threads: 0
  fps: 30
  overlays: first
