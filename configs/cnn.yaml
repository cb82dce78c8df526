# The paper's pipeline: CornerdetNet corners (§3.1), RejectorNet + RecogNet quads (§3.2), on
# libtorch (docs/cnn.md); triangulation as in classic-shitomasi.yaml. scripts/demo runs this.
# Compare detectors by changing one line: corner_detector.plugin.
# Every option and its default: suitcap-run --list-plugins; docs/config.md.
corner_detector:
  plugin: cnn
  # model: "" is the shipped models/cornerdet/cornerdet.pt (installed as lib/suitcap/models/cornerdet.pt);
  # an absolute path or one relative to the working directory selects another file.
  sha256: 8a546ab52ad15f1854d8243a835cfc75f013c25eb170a392007eeb01fe5fe199  # models/cornerdet/model.json
  threshold: 0.3
  refine: true
  threads: 1
candidate_quads:
  max_edge_px: 60
quad_classifier:
  plugin: cnn
  # rejector_model / recognet_model: "" are the shipped models/quadnets/*.pt (lib/suitcap/models/).
  rejector_sha256: 89a27551049ac25022319c231f15f4a57abb94414f4585efa07fed709513f010  # models/quadnets/rejector.json
  recognet_sha256: 1975948e3191d6200fc07c351bfa39a73e0182c07885cfbd2478b75e5d084ce2  # models/quadnets/recognet.json
  min_upright: 0.5
  max_other: 0.5
  half_turn: true
  max_flipped: 0.5
  min_code_confidence: 0.9
  batch: 64  # smaller network calls stay in cache (docs/cnn.md)
  threads: 1
labeling:
  require_two_quads: false
triangulator:
  plugin: ransac
inpainter:
  plugin: none
image:
  bayer: none
run:
  threads: 0
  fps: 30
  overlays: first
