suitcap_module(labeling SOURCES labeling.cc multiview.cc temporal.cc PUBLIC suitcap::stages suitcap::suit suitcap::camera)
suitcap_module_test(labeling_test SOURCES labeling_test.cc LIBS suitcap::labeling opencv_imgproc)
suitcap_module_test(multiview_test SOURCES multiview_test.cc LIBS suitcap::labeling suitcap::camera)
suitcap_module_test(temporal_test SOURCES temporal_test.cc LIBS suitcap::labeling suitcap::camera)
