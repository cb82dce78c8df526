suitcap_module(quads SOURCES candidate_quads.cc PUBLIC suitcap::stages PRIVATE opencv_imgproc)
suitcap_module_test(candidate_quads_test SOURCES candidate_quads_test.cc LIBS suitcap::quads opencv_imgproc)
