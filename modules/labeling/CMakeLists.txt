suitcap_module(labeling SOURCES labeling.cc PUBLIC suitcap::stages suitcap::suit)
suitcap_module_test(labeling_test SOURCES labeling_test.cc LIBS suitcap::labeling opencv_imgproc)
