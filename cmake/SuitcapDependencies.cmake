# Every external dependency, in one place. Debian 12 packages unless noted;
# scripts/setup installs them. See ../shared/DEPENDENCIES.md for the traps.
find_package(Threads REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Ceres 2 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TESSERACT REQUIRED IMPORTED_TARGET tesseract lept)

# libmrcal (Debian libmrcal-dev): no CMake config; mrcal.h has no extern "C"
# guard, so it is included inside extern "C" {} where used.
find_path(MRCAL_INCLUDE_DIR mrcal/mrcal.h REQUIRED)
find_library(MRCAL_LIBRARY mrcal REQUIRED)
add_library(suitcap::mrcal UNKNOWN IMPORTED)
set_target_properties(suitcap::mrcal PROPERTIES IMPORTED_LOCATION ${MRCAL_LIBRARY}
                                                INTERFACE_INCLUDE_DIRECTORIES ${MRCAL_INCLUDE_DIR})

# Python: the venv that scripts/setup made (ezc3d and pybind11 come from PyPI).
find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# ezc3d (PyPI wheel, maintained C3D reader/writer): the wheel carries
# libezc3d.so and the C++ headers; its own CMake config points at the wrong
# include directory, so we import it by hand.
execute_process(
  COMMAND ${Python_EXECUTABLE} -c "import ezc3d, os, sys; print(os.path.dirname(ezc3d.__file__)); print(sys.prefix)"
  OUTPUT_VARIABLE _ezc3d_out RESULT_VARIABLE _ezc3d_rc OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT _ezc3d_rc EQUAL 0)
  message(FATAL_ERROR "ezc3d is not installed in ${Python_EXECUTABLE}'s environment (pip install ezc3d); run scripts/setup")
endif()
string(REPLACE "\n" ";" _ezc3d_out "${_ezc3d_out}")
list(GET _ezc3d_out 0 SUITCAP_EZC3D_LIBDIR)
list(GET _ezc3d_out 1 _py_prefix)
find_path(EZC3D_INCLUDE_DIR ezc3d/ezc3d.h HINTS ${_py_prefix}/include NO_DEFAULT_PATH REQUIRED)
add_library(suitcap::ezc3d SHARED IMPORTED)
set_target_properties(suitcap::ezc3d PROPERTIES
  IMPORTED_LOCATION ${SUITCAP_EZC3D_LIBDIR}/libezc3d.so
  IMPORTED_NO_SONAME OFF
  INTERFACE_INCLUDE_DIRECTORIES "${EZC3D_INCLUDE_DIR};${EZC3D_INCLUDE_DIR}/ezc3d")

if(SUITCAP_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()

# libtorch from the PyPI torch wheel, CPU only, for the CNN plugins. The
# wheel's TorchConfig (find_package(Torch)) wants a CUDA toolkit and nvcc, so
# this imports libtorch_cpu + libc10 by hand. Only CNN plugins link it (they
# are dlopen'ed RTLD_LOCAL with hidden symbols; suitcap-run does not link
# torch). Without the wheel the CNN plugins are not built.
option(SUITCAP_WITH_TORCH "Build the libtorch CNN plugins (needs the torch wheel in Python's environment)" ON)
if(SUITCAP_WITH_TORCH)
  execute_process(
    COMMAND ${Python_EXECUTABLE} -c "import os, torch; print(os.path.dirname(torch.__file__))"
    OUTPUT_VARIABLE SUITCAP_TORCH_DIR RESULT_VARIABLE _torch_rc OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(_torch_rc EQUAL 0 AND EXISTS ${SUITCAP_TORCH_DIR}/lib/libtorch_cpu.so)
    find_package(OpenSSL REQUIRED COMPONENTS Crypto)  # SHA-256 of model files
    add_library(suitcap::c10 SHARED IMPORTED)
    set_target_properties(suitcap::c10 PROPERTIES IMPORTED_LOCATION ${SUITCAP_TORCH_DIR}/lib/libc10.so)
    add_library(suitcap::torch SHARED IMPORTED)
    set_target_properties(suitcap::torch PROPERTIES
      IMPORTED_LOCATION ${SUITCAP_TORCH_DIR}/lib/libtorch_cpu.so
      INTERFACE_INCLUDE_DIRECTORIES "${SUITCAP_TORCH_DIR}/include;${SUITCAP_TORCH_DIR}/include/torch/csrc/api/include"
      INTERFACE_COMPILE_DEFINITIONS "_GLIBCXX_USE_CXX11_ABI=1"
      INTERFACE_LINK_LIBRARIES suitcap::c10)
    message(STATUS "libtorch (CPU) from ${SUITCAP_TORCH_DIR}")
  else()
    message(STATUS "torch wheel not found in ${Python_EXECUTABLE}'s environment: CNN plugins not built")
  endif()
endif()
