# Cross-module C++ suites: the per-interface plugin conformance kits, the
# plugin loader's failure modes (with real broken plugins), and the pipeline
# on a rendered capture.
#
# The capture comes from the synthetic studio (suitcap synth patch, seeded),
# made once by a ctest fixture: synthesize, don't store.
set(SUITCAP_TEST_CAPTURE ${CMAKE_BINARY_DIR}/test-capture)
add_test(NAME studio_capture
  COMMAND ${Python_EXECUTABLE} -m suitcap.cli synth patch --out ${SUITCAP_TEST_CAPTURE} --seed 7 --frames 2 --force --quiet)
set_tests_properties(studio_capture PROPERTIES FIXTURES_SETUP capture ENVIRONMENT "PYTHONPATH=${PROJECT_SOURCE_DIR}/python")

add_library(suitcap_test_support STATIC cpp/test_support.cc)
target_link_libraries(suitcap_test_support PUBLIC suitcap::pipeline GTest::gtest nlohmann_json::nlohmann_json opencv_imgcodecs)
target_compile_definitions(suitcap_test_support PUBLIC
  SUITCAP_TEST_CAPTURE="${SUITCAP_TEST_CAPTURE}"
  SUITCAP_TEST_PLUGIN_DIR="${SUITCAP_PLUGIN_OUTPUT_DIR}"
  SUITCAP_TEST_BROKEN_PLUGIN_DIR="${CMAKE_BINARY_DIR}/test-plugins"
  SUITCAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(TARGET suitcap_cnn)
  target_compile_definitions(suitcap_test_support PUBLIC SUITCAP_TEST_HAVE_CNN=1)
endif()
if(TARGET suitcap_cnn_quads)
  target_compile_definitions(suitcap_test_support PUBLIC SUITCAP_TEST_HAVE_CNN_QUADS=1)
endif()

function(suitcap_suite name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE suitcap_test_support GTest::gtest_main)
  # Plugins must be built (and their manifests written) before the suites run.
  add_dependencies(${name} suitcap_harris suitcap_shitomasi suitcap_tesseract suitcap_ransac suitcap_dlt
                   suitcap_none suitcap_laplacian suitcap_lbs suitcap_test_noentry suitcap_test_badabi suitcap_test_refuse suitcap_test_throws)
  if(TARGET suitcap_cnn)
    add_dependencies(${name} suitcap_cnn)
  endif()
  if(TARGET suitcap_cnn_quads)
    add_dependencies(${name} suitcap_cnn_quads)
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES FIXTURES_REQUIRED capture)
endfunction()

suitcap_suite(conformance_test cpp/conformance_test.cc)
suitcap_suite(plugin_loader_test cpp/plugin_loader_test.cc)
suitcap_suite(pipeline_test cpp/pipeline_test.cc)
target_link_libraries(pipeline_test PRIVATE suitcap::ezc3d)
set_target_properties(pipeline_test PROPERTIES BUILD_RPATH "${SUITCAP_EZC3D_LIBDIR}")

# The `cnn` quad classifier with tiny TorchScript models it synthesizes itself
# (libtorch in the test too; no capture needed).
if(TARGET suitcap_cnn_quads)
  add_executable(cnn_quads_test ${PROJECT_SOURCE_DIR}/plugins/cnn_quads/cnn_quads_test.cc)
  target_link_libraries(cnn_quads_test PRIVATE suitcap_test_support suitcap::torch GTest::gtest_main)
  target_include_directories(cnn_quads_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp)
  set_target_properties(cnn_quads_test PROPERTIES BUILD_RPATH "${SUITCAP_TORCH_DIR}/lib")
  add_dependencies(cnn_quads_test suitcap_cnn_quads suitcap_cnn)
  gtest_discover_tests(cnn_quads_test DISCOVERY_TIMEOUT 60)
endif()
