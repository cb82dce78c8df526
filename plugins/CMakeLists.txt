# suitcap_add_plugin(NAME SOURCES ... LIBS ... [DEFINITIONS ...]): a stage
# plugin library "suitcap_<name>.so" with hidden symbols (only the versioned C
# entry point is exported), placed in lib/suitcap/plugins/ with its manifest
# generated from the built library.
if(SKBUILD)
  set(SUITCAP_PLUGIN_DEST ${SKBUILD_DATA_DIR}/${SUITCAP_PLUGIN_INSTALL_DIR})
else()
  set(SUITCAP_PLUGIN_DEST ${SUITCAP_PLUGIN_INSTALL_DIR})
endif()

function(suitcap_add_plugin name)
  cmake_parse_arguments(P "NO_MANIFEST;NO_INSTALL" "OUTPUT_DIR" "SOURCES;LIBS;DEFINITIONS" ${ARGN})
  if(NOT P_OUTPUT_DIR)
    set(P_OUTPUT_DIR ${SUITCAP_PLUGIN_OUTPUT_DIR})
  endif()
  add_library(suitcap_${name} MODULE ${P_SOURCES})
  target_link_libraries(suitcap_${name} PRIVATE suitcap::stages ${P_LIBS})
  target_include_directories(suitcap_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})  # plugins/cnn_common
  target_compile_definitions(suitcap_${name} PRIVATE ${P_DEFINITIONS})
  set_target_properties(suitcap_${name} PROPERTIES
    PREFIX ""
    CXX_VISIBILITY_PRESET hidden
    VISIBILITY_INLINES_HIDDEN ON
    LIBRARY_OUTPUT_DIRECTORY ${P_OUTPUT_DIR})
  target_link_options(suitcap_${name} PRIVATE -Wl,--no-undefined)
  if(NOT P_NO_INSTALL)
    install(TARGETS suitcap_${name} LIBRARY DESTINATION ${SUITCAP_PLUGIN_DEST})
  endif()
  if(NOT P_NO_MANIFEST)
    add_custom_command(TARGET suitcap_${name} POST_BUILD
      COMMAND suitcap-plugin-manifest $<TARGET_FILE:suitcap_${name}>
              ${P_OUTPUT_DIR}/suitcap_${name}.suitcap-plugin.json
      COMMENT "manifest of plugin ${name}" VERBATIM)
    add_dependencies(suitcap_${name} suitcap-plugin-manifest)
    if(NOT P_NO_INSTALL)
      install(FILES ${P_OUTPUT_DIR}/suitcap_${name}.suitcap-plugin.json DESTINATION ${SUITCAP_PLUGIN_DEST})
    endif()
  endif()
endfunction()

suitcap_add_plugin(harris SOURCES opencv_corners/opencv_corners.cc LIBS opencv_imgproc DEFINITIONS SUITCAP_HARRIS)
suitcap_add_plugin(shitomasi SOURCES opencv_corners/opencv_corners.cc LIBS opencv_imgproc)
suitcap_add_plugin(tesseract SOURCES tesseract/tesseract_classifier.cc LIBS PkgConfig::TESSERACT opencv_imgproc)
suitcap_add_plugin(ransac SOURCES triangulate/triangulate.cc LIBS suitcap::geometry DEFINITIONS SUITCAP_TRIANGULATOR_RANSAC)
suitcap_add_plugin(dlt SOURCES triangulate/triangulate.cc LIBS suitcap::geometry)
suitcap_add_plugin(none SOURCES inpaint_none/inpaint_none.cc)
suitcap_add_plugin(laplacian SOURCES inpaint_body/inpaint_body.cc LIBS suitcap::body DEFINITIONS SUITCAP_INPAINTER_LAPLACIAN)
suitcap_add_plugin(lbs SOURCES inpaint_body/inpaint_body.cc LIBS suitcap::body)

# CornerdetNet on libtorch (docs/cnn.md). The shipped model goes to
# lib/suitcap/models/ next to the plugins, the plugin's default `model`.
if(TARGET suitcap::torch)
  suitcap_add_plugin(cnn SOURCES cnn_corners/cnn_corners.cc LIBS suitcap::torch OpenSSL::Crypto opencv_core nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
  set_target_properties(suitcap_cnn PROPERTIES BUILD_RPATH "${SUITCAP_TORCH_DIR}/lib" INSTALL_RPATH "${SUITCAP_TORCH_DIR}/lib")
  set(SUITCAP_MODEL_DIR ${SUITCAP_PLUGIN_OUTPUT_DIR}/../models)
  add_custom_command(TARGET suitcap_cnn POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${PROJECT_SOURCE_DIR}/models/cornerdet/cornerdet.pt ${SUITCAP_MODEL_DIR}/cornerdet.pt
    COMMENT "shipped CornerdetNet model" VERBATIM)
  install(FILES ${PROJECT_SOURCE_DIR}/models/cornerdet/cornerdet.pt DESTINATION ${SUITCAP_PLUGIN_DEST}/../models)
  # CornerVerifyNet, the detector's optional second look (verify_threshold > 0; configs/cnn.yaml).
  set(_verifier ${PROJECT_SOURCE_DIR}/models/cornerdet/cornerverify.pt)
  if(EXISTS ${_verifier})
    add_custom_command(OUTPUT ${SUITCAP_MODEL_DIR}/cornerverify.pt
      COMMAND ${CMAKE_COMMAND} -E copy_if_different ${_verifier} ${SUITCAP_MODEL_DIR}/cornerverify.pt
      DEPENDS ${_verifier} COMMENT "shipped CornerVerifyNet model" VERBATIM)
    add_custom_target(suitcap_cornerverify_model DEPENDS ${SUITCAP_MODEL_DIR}/cornerverify.pt)
    add_dependencies(suitcap_cnn suitcap_cornerverify_model)
    install(FILES ${_verifier} DESTINATION ${SUITCAP_PLUGIN_DEST}/../models)
  else()
    message(STATUS "models/cornerdet/cornerverify.pt not found: the cnn corner detector is built without its verifier")
  endif()

  # RejectorNet + RecogNet quad classifier (plugin name `cnn` too: the registry
  # keys on (stage, name)); its shipped models are its defaults, next to
  # cornerdet.pt. Until they are trained the plugin builds without them (it
  # then needs rejector_model / recognet_model); re-run cmake once they exist.
  suitcap_add_plugin(cnn_quads SOURCES cnn_quads/cnn_quads.cc LIBS suitcap::torch OpenSSL::Crypto opencv_core nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
  set_target_properties(suitcap_cnn_quads PROPERTIES BUILD_RPATH "${SUITCAP_TORCH_DIR}/lib" INSTALL_RPATH "${SUITCAP_TORCH_DIR}/lib")
  # (A file dependency rather than POST_BUILD, so a retrained model is copied
  # again without relinking the plugin.)
  set(_quadnet_copies "")
  foreach(_net rejector recognet)
    set(_model ${PROJECT_SOURCE_DIR}/models/quadnets/${_net}.pt)
    if(EXISTS ${_model})
      add_custom_command(OUTPUT ${SUITCAP_MODEL_DIR}/${_net}.pt
        COMMAND ${CMAKE_COMMAND} -E copy_if_different ${_model} ${SUITCAP_MODEL_DIR}/${_net}.pt
        DEPENDS ${_model} COMMENT "shipped ${_net} model" VERBATIM)
      list(APPEND _quadnet_copies ${SUITCAP_MODEL_DIR}/${_net}.pt)
      install(FILES ${_model} DESTINATION ${SUITCAP_PLUGIN_DEST}/../models)
    else()
      message(STATUS "models/quadnets/${_net}.pt not found: the cnn quad classifier is built without its shipped model")
    endif()
  endforeach()
  if(_quadnet_copies)
    add_custom_target(suitcap_quadnet_models DEPENDS ${_quadnet_copies})
    add_dependencies(suitcap_cnn_quads suitcap_quadnet_models)
  endif()
endif()

if(SUITCAP_BUILD_TESTS)
  add_subdirectory(testing)
endif()
