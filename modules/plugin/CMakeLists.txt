suitcap_module(plugin SOURCES plugin_registry.cc PUBLIC suitcap::stages PRIVATE nlohmann_json::nlohmann_json ${CMAKE_DL_LIBS})
