suitcap_module(geometry SOURCES triangulation.cc PUBLIC suitcap::camera PRIVATE Ceres::ceres)
suitcap_module_test(triangulation_test SOURCES triangulation_test.cc LIBS suitcap::geometry suitcap::camera)
