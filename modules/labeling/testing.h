// A small suit for the labeling tests.
#pragma once

#include "suit/suit.h"

namespace suitcap::test_util {

//   0 ---- 1      2 ---- 3          codes: (0,0) AB  (0,2) CD
//   |  AB  |      |  CD  |                 (1,1) EF
//   4 ---- 5 ---- 6 ---- 7                 (2,0) BA  (2,2) DC
//          |  EF  |
//   8 ---- 9 ----10 ----11
//   |  BA  |      |  DC  |
//  12 ----13     14 ----15
inline Suit GridSuit() {
  return Suit::FromJson(R"({
    "format": "suitcap.suit", "version": 1, "name": "grid",
    "alphabet": "ABCDEF", "num_corners": 16,
    "codes": [ {"code": "AB", "corners": [0, 1, 5, 4]},
               {"code": "CD", "corners": [2, 3, 7, 6]},
               {"code": "EF", "corners": [5, 6, 10, 9]},
               {"code": "BA", "corners": [8, 9, 13, 12]},
               {"code": "DC", "corners": [10, 11, 15, 14]} ] })",
                        "grid-suit");
}

}  // namespace suitcap::test_util
