# SUITCAP_ASAN / SUITCAP_UBSAN: instrument everything (the C++ test job runs
# with them; see scripts/test --sanitize).
if(SUITCAP_ASAN)
  add_compile_options(-fsanitize=address -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address)
endif()
if(SUITCAP_UBSAN)
  add_compile_options(-fsanitize=undefined -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=undefined)
endif()
