cmake_minimum_required(VERSION 3.25)
project(suitcap VERSION 0.1.0 LANGUAGES C CXX)

# suitcap: labeled 4D points and complete meshes from multi-camera images of a
# checkerboard suit. Layers and data flow: docs/architecture.md.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

option(SUITCAP_BUILD_TESTS "Build the GoogleTest suites" ON)
option(SUITCAP_BUILD_PYTHON "Build the suitcap._core Python module" ON)
option(SUITCAP_ASAN "Build with AddressSanitizer" OFF)
option(SUITCAP_UBSAN "Build with UndefinedBehaviorSanitizer" OFF)

include(cmake/SuitcapSanitizers.cmake)
include(cmake/SuitcapDependencies.cmake)

# Build tree mirrors the install tree: bin/ and lib/suitcap/plugins/, so the
# loader's default search path (<binary dir>/../lib/suitcap/plugins) works in
# both.
set(SUITCAP_PLUGIN_INSTALL_DIR lib/suitcap/plugins)
set(SUITCAP_PLUGIN_OUTPUT_DIR ${CMAKE_BINARY_DIR}/${SUITCAP_PLUGIN_INSTALL_DIR})
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

if(SUITCAP_BUILD_TESTS)
  enable_testing()
  include(GoogleTest)
endif()

add_compile_options(-Wall -Wextra -Wno-unused-parameter)

add_subdirectory(modules)
add_subdirectory(plugins)
if(SUITCAP_BUILD_PYTHON)
  add_subdirectory(python)
endif()
if(SUITCAP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
