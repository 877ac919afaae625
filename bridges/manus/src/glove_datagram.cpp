#include "glove_datagram.hpp"

#include <cstring>

namespace lima {
namespace {

void PutLE(std::uint8_t* p, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}

}  // namespace

void EncodeGloveSample(const GloveSample& s, std::array<std::uint8_t, kDatagramSize>& out) {
  std::uint8_t* p = out.data();
  std::memcpy(p, "LMG1", 4);
  PutLE(p + 4, s.seq, 4);
  PutLE(p + 8, s.device_t_ns, 8);
  p[16] = static_cast<std::uint8_t>(s.side);
  p[17] = s.valid ? 1 : 0;
  PutLE(p + 18, 0, 2);
  for (std::size_t i = 0; i < kGloveAngles; ++i) {
    std::uint32_t bits;
    static_assert(sizeof(bits) == sizeof(float), "float32 expected");
    std::memcpy(&bits, &s.angles_deg[i], sizeof(bits));
    PutLE(p + 20 + 4 * i, bits, 4);
  }
}

}  // namespace lima
