add_executable(suitcap-run suitcap_run.cc)
target_link_libraries(suitcap-run PRIVATE suitcap::pipeline CLI11::CLI11)
# libezc3d lives in the Python environment (PyPI wheel).
set_target_properties(suitcap-run PROPERTIES
  BUILD_RPATH "${SUITCAP_EZC3D_LIBDIR}"
  INSTALL_RPATH "${SUITCAP_EZC3D_LIBDIR}")

add_executable(suitcap-plugin-manifest plugin_manifest.cc)
target_link_libraries(suitcap-plugin-manifest PRIVATE suitcap::plugin suitcap::util)
