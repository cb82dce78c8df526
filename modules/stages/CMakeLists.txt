# Stage interfaces, the plugin C ABI and the SDK plugins are written with.
suitcap_module(stages SOURCES types.cc abi_convert.cc PUBLIC suitcap::camera suitcap::util opencv_core)
