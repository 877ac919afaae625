// One glove sample as the Python receiver reads it (teleop/manus_protocol.py), 100 bytes little-endian:
//   "LMG1" | uint32 seq | uint64 device time ns | uint8 side (0 left, 1 right) | uint8 flags (bit 0 valid)
//   | uint16 reserved (0) | 20 x float32 ergonomics angles in degrees, Manus order.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace lima {

constexpr std::size_t kGloveAngles = 20;
constexpr std::size_t kDatagramSize = 4 + 4 + 8 + 1 + 1 + 2 + 4 * kGloveAngles;

enum class Side : std::uint8_t { kLeft = 0, kRight = 1 };

struct GloveSample {
  std::uint32_t seq = 0;
  std::uint64_t device_t_ns = 0;
  Side side = Side::kLeft;
  bool valid = true;
  std::array<float, kGloveAngles> angles_deg{};
};

// Writes the datagram into out; explicit little-endian, whatever the host's byte order.
void EncodeGloveSample(const GloveSample& sample, std::array<std::uint8_t, kDatagramSize>& out);

}  // namespace lima
