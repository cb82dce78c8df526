# The actor body model, skinning, pose fit, rest-mesh operators and hole
# filling (docs/body.md).
#
# CHOLMOD (Debian libsuitesparse-dev 5.12: no CMake config, headers in
# include/suitesparse) and CGAL 5.5 (header-only; its config gives CGAL::CGAL
# with gmp/mpfr) are found here because only this module uses them; they
# belong in cmake/SuitcapDependencies.cmake with the other dependencies.
find_path(SUITCAP_CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(SUITCAP_CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITCAP_SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
if(NOT TARGET suitcap::cholmod)
  add_library(suitcap::cholmod UNKNOWN IMPORTED)
  set_target_properties(suitcap::cholmod PROPERTIES
    IMPORTED_LOCATION ${SUITCAP_CHOLMOD_LIBRARY}
    INTERFACE_INCLUDE_DIRECTORIES ${SUITCAP_CHOLMOD_INCLUDE_DIR}
    INTERFACE_LINK_LIBRARIES ${SUITCAP_SUITESPARSECONFIG_LIBRARY})
endif()
set(CGAL_DO_NOT_WARN_ABOUT_CMAKE_BUILD_TYPE TRUE)
find_package(CGAL 5 REQUIRED)

suitcap_module(body SOURCES actor_model.cc skinning.cc pose_fit.cc mesh_ops.cc geodesic.cc hole_fill.cc rest_mesh.cc
  refine.cc
  PUBLIC Eigen3::Eigen suitcap::util
  PRIVATE Ceres::ceres suitcap::cholmod CGAL::CGAL nlohmann_json::nlohmann_json)
# The heat method (Heat_method_3) solves with Eigen.
set_source_files_properties(geodesic.cc PROPERTIES COMPILE_DEFINITIONS CGAL_EIGEN3_ENABLED)
# CGAL 5.5's Eigen_sparse_matrix default constructor leaves the bool
# m_is_symmetric uninitialised and swap() reads it (CGAL/Eigen_sparse_matrix.h
# :55 and :107; UBSan: "load of value 86, which is not a valid value for type
# 'bool'"), which the heat method's temporaries hit: a bug in the library's
# header, not ours. That check only, in this file only; the geodesic tests
# check the distances themselves.
if(SUITCAP_UBSAN)
  set_source_files_properties(geodesic.cc PROPERTIES COMPILE_OPTIONS "-fno-sanitize=bool")
endif()

suitcap_module_test(actor_model_test SOURCES actor_model_test.cc LIBS suitcap::body nlohmann_json::nlohmann_json)
suitcap_module_test(skinning_test SOURCES skinning_test.cc LIBS suitcap::body)
suitcap_module_test(pose_fit_test SOURCES pose_fit_test.cc LIBS suitcap::body)
suitcap_module_test(mesh_ops_test SOURCES mesh_ops_test.cc LIBS suitcap::body)
suitcap_module_test(hole_fill_test SOURCES hole_fill_test.cc LIBS suitcap::body)
suitcap_module_test(rest_mesh_test SOURCES rest_mesh_test.cc LIBS suitcap::body)
suitcap_module_test(refine_test SOURCES refine_test.cc LIBS suitcap::body)

# The `laplacian` and `lbs` inpainter plugins through the plugin registry (a
# cross-module suite: it belongs with the others in tests/CMakeLists.txt, it
# is registered here only to keep this change to the body files).
if(SUITCAP_BUILD_TESTS)
  add_executable(inpaint_body_test ${PROJECT_SOURCE_DIR}/plugins/inpaint_body/inpaint_body_test.cc)
  target_link_libraries(inpaint_body_test PRIVATE suitcap::body suitcap::plugin GTest::gtest GTest::gtest_main)
  target_compile_definitions(inpaint_body_test PRIVATE SUITCAP_BODY_TEST_PLUGIN_DIR="${SUITCAP_PLUGIN_OUTPUT_DIR}")
  add_dependencies(inpaint_body_test suitcap_laplacian suitcap_lbs)
  gtest_discover_tests(inpaint_body_test DISCOVERY_TIMEOUT 60)
endif()
