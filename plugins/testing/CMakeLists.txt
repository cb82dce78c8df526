# Deliberately broken plugins for the loader's failure-mode tests
# (tests/cpp/plugin_loader_test.cc). Never installed.
set(_dir ${CMAKE_BINARY_DIR}/test-plugins)
suitcap_add_plugin(test_noentry SOURCES noentry.cc OUTPUT_DIR ${_dir} NO_MANIFEST NO_INSTALL)
suitcap_add_plugin(test_badabi SOURCES badabi.cc OUTPUT_DIR ${_dir} NO_MANIFEST NO_INSTALL)
suitcap_add_plugin(test_refuse SOURCES refuse.cc OUTPUT_DIR ${_dir} NO_MANIFEST NO_INSTALL)
suitcap_add_plugin(test_throws SOURCES throws.cc OUTPUT_DIR ${_dir} NO_INSTALL)
