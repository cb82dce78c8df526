suitcap_module(camera SOURCES camera.cc PUBLIC Eigen3::Eigen PRIVATE suitcap::util suitcap::mrcal)
suitcap_module_test(camera_test SOURCES camera_test.cc LIBS suitcap::camera suitcap::util)
