// An environment snapshot in binary files: ReTRy's banks and lanes in its checkpoint,
// critiq_train's saved states in its own.
#pragma once

#include <cstdint>

#include "env.h"
#include "io/binary_io.h"

namespace critiq {

inline void PutSnapshot(BinaryWriter& w, const EnvSnapshot& s) {
  w.PutVec(s.sim);
  w.PutVec(s.tried);
  w.Put(static_cast<int32_t>(s.context));
  w.Put(static_cast<int32_t>(s.steps));
  w.Put(static_cast<uint8_t>(s.done));
}
inline void GetSnapshot(BinaryReader& r, EnvSnapshot* s) {
  r.GetVec(&s->sim, 1 << 20);
  r.GetVec(&s->tried, 1 << 10);
  s->context = r.Get<int32_t>();
  s->steps = r.Get<int32_t>();
  s->done = r.Get<uint8_t>() != 0;
}

}  // namespace critiq
