# The classic pipeline with OpenCV Shi-Tomasi corners (paper §6.2 baseline).
# Compare detectors by changing one line: corner_detector.plugin.
# Every option and its default: suitcap-run --list-plugins; docs/config.md.
corner_detector:
  plugin: shitomasi
  quality_level: 0.05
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
