suitcap_module(pipeline SOURCES config.cc capture.cc pipeline.cc
  PUBLIC suitcap::plugin suitcap::quads suitcap::labeling suitcap::image suitcap::suit
  PRIVATE yaml-cpp nlohmann_json::nlohmann_json suitcap::ezc3d opencv_imgproc opencv_imgcodecs)
suitcap_module_test(config_test SOURCES config_test.cc LIBS suitcap::pipeline)
