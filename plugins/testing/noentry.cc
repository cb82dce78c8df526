// A shared library without the suitcap entry point.
extern "C" __attribute__((visibility("default"))) int not_a_plugin() { return 42; }
