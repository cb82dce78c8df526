# suitcap._core: the C++ stages and pipeline for Python (pybind11 from PyPI;
# Debian's 2.10 crashes with numpy 2, see ../shared/DEPENDENCIES.md).
execute_process(COMMAND ${Python_EXECUTABLE} -m pybind11 --cmakedir
                OUTPUT_VARIABLE _pybind11_dir OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0)
  message(FATAL_ERROR "pybind11 is not installed in ${Python_EXECUTABLE}'s environment; run scripts/setup")
endif()
set(pybind11_DIR ${_pybind11_dir})
find_package(pybind11 CONFIG REQUIRED)

pybind11_add_module(_core bindings.cc bindings_body.cc bindings_body_fit.cc)
target_link_libraries(_core PRIVATE suitcap::pipeline suitcap::geometry suitcap::quads suitcap::body)
set_target_properties(_core PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/suitcap
  BUILD_RPATH "${SUITCAP_EZC3D_LIBDIR}"
  INSTALL_RPATH "$ORIGIN/../ezc3d;${SUITCAP_EZC3D_LIBDIR}")

# Installed layout (pip install . / scikit-build-core, or cmake --install):
#   <site-packages>/suitcap/_core*.so, <prefix>/bin/suitcap-run,
#   <prefix>/lib/suitcap/plugins/*.so + manifests.
if(SKBUILD)
  install(TARGETS _core LIBRARY DESTINATION suitcap)
  install(TARGETS suitcap-run RUNTIME DESTINATION ${SKBUILD_SCRIPTS_DIR})
else()
  install(TARGETS _core LIBRARY DESTINATION lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/site-packages/suitcap)
  install(TARGETS suitcap-run RUNTIME DESTINATION bin)
endif()
