// A plugin whose table claims another ABI version.
#include "stages/plugin_abi.h"

static int32_t Create(const suitcap_kv_v1*, int32_t, void**, suitcap_error_v1*) { return SUITCAP_FAILED; }
static void Destroy(void*) {}
static const suitcap_corner_detector_api_v1 kApi = {nullptr};
static const suitcap_plugin_v1 kTable = {sizeof(suitcap_plugin_v1),
                                         999,
                                         SUITCAP_STAGE_CORNER_DETECTOR,
                                         "test_badabi",
                                         "0.0.1",
                                         "claims ABI 999",
                                         0,
                                         nullptr,
                                         &Create,
                                         &Destroy,
                                         &kApi};
extern "C" __attribute__((visibility("default"))) const suitcap_plugin_v1* suitcap_plugin_init_v1(uint32_t) {
  return &kTable;
}
