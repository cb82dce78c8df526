// A plugin that refuses every host ABI version.
#include "stages/plugin_abi.h"

extern "C" __attribute__((visibility("default"))) const suitcap_plugin_v1* suitcap_plugin_init_v1(uint32_t) {
  return nullptr;
}
