suitcap_module(image SOURCES image_io.cc PUBLIC opencv_core PRIVATE suitcap::util opencv_imgproc opencv_imgcodecs)
suitcap_module_test(image_io_test SOURCES image_io_test.cc LIBS suitcap::image suitcap::util opencv_imgcodecs opencv_imgproc)
