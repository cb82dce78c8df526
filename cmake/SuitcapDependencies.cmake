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
