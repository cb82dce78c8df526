# SUITCAP_ASAN / SUITCAP_UBSAN: instrument everything (the C++ test job runs
# with them; see scripts/test --sanitize).
if(SUITCAP_ASAN)
  add_compile_options(-fsanitize=address -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address)
  # Eigen turns EIGEN_MALLOC_ALREADY_ALIGNED off under ASan (its
  # handmade_aligned_malloc), but Debian's libceres.a was built without ASan
  # (plain malloc/free): Eigen templates instantiated on both sides of that
  # line (Ceres' EigenSparseCholesky) then free what the other allocated
  # ("attempting free on address which was not malloc()-ed"). glibc's and
  # ASan's malloc both align to 16 bytes, Eigen's default here.
  add_compile_definitions(EIGEN_MALLOC_ALREADY_ALIGNED=1)
endif()
if(SUITCAP_UBSAN)
  add_compile_options(-fsanitize=undefined -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=undefined)
endif()
