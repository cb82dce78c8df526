suitcap_module(util SOURCES error.cc atomic_file.cc progress.cc options.cc PUBLIC Threads::Threads)
suitcap_module_test(util_test SOURCES util_test.cc LIBS suitcap::util)
