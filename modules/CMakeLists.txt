# One folder per module, one static (PIC) library each, so plugins can link
# the modules they need without any C++ crossing the dlopen boundary.
# Headers are included as "<module>/<file>.h" from this directory.
function(suitcap_module name)
  cmake_parse_arguments(M "" "" "SOURCES;PUBLIC;PRIVATE" ${ARGN})
  add_library(suitcap_${name} STATIC ${M_SOURCES})
  target_include_directories(suitcap_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
  target_link_libraries(suitcap_${name} PUBLIC ${M_PUBLIC} PRIVATE ${M_PRIVATE})
  add_library(suitcap::${name} ALIAS suitcap_${name})
endfunction()

# Unit tests live next to their module: <module>/<file>_test.cc.
function(suitcap_module_test name)
  if(SUITCAP_BUILD_TESTS)
    cmake_parse_arguments(T "" "" "SOURCES;LIBS" ${ARGN})
    add_executable(${name} ${T_SOURCES})
    target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  endif()
endfunction()

add_subdirectory(util)
add_subdirectory(image)
add_subdirectory(camera)
add_subdirectory(suit)
add_subdirectory(geometry)
add_subdirectory(stages)
add_subdirectory(plugin)
add_subdirectory(quads)
add_subdirectory(labeling)
add_subdirectory(body)
add_subdirectory(pipeline)
add_subdirectory(exe)
