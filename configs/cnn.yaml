# The pipeline with the CornerdetNet corner detector (paper §3.1, docs/cnn.md) on libtorch;
# the rest as in classic-shitomasi.yaml.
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
  plugin: tesseract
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
