suitcap_module(suit SOURCES suit.cc PUBLIC Eigen3::Eigen PRIVATE suitcap::util nlohmann_json::nlohmann_json)
suitcap_module_test(suit_test SOURCES suit_test.cc LIBS suitcap::suit suitcap::util nlohmann_json::nlohmann_json)
