// The stub SDK behind stub/ManusSDK.h, for tests: one host on loopback; once connected, an ergonomics
// stream at 90 Hz with a left glove (id 101, its 20 angles in the Left* half) and a right glove (id 202,
// the Right* half). Sample k carries angle j = (j + 1) + 0.5 k degrees on the left hand and the negative
// on the right, so that a test can check every value the bridge forwards.
#include "ManusSDK.h"

#include <atomic>
#include <chrono>
#include <cstring>
#include <thread>

namespace {

ErgonomicsStreamCallback_t g_ergonomics = nullptr;
std::atomic<bool> g_running{false};
std::thread g_stream;

void Stream() {
  for (std::uint64_t k = 0; g_running; ++k) {
    ErgonomicsStream s{};
    s.publishTime.time = k;
    s.dataCount = 2;
    s.data[0].id = 101;
    s.data[1].id = 202;
    for (int j = 0; j < 20; ++j) {
      const float a = static_cast<float>(j + 1) + 0.5f * static_cast<float>(k);
      s.data[0].data[ErgonomicsDataType_LeftFingerThumbMCPSpread + j] = a;
      s.data[1].data[ErgonomicsDataType_RightFingerThumbMCPSpread + j] = -a;
    }
    if (g_ergonomics != nullptr) g_ergonomics(&s);
    std::this_thread::sleep_for(std::chrono::microseconds(11111));
  }
}

}  // namespace

extern "C" {

SDKReturnCode CoreSdk_InitializeCore(void) { return SDKReturnCode_Success; }

SDKReturnCode CoreSdk_ShutDown(void) {
  g_running = false;
  if (g_stream.joinable()) g_stream.join();
  return SDKReturnCode_Success;
}

void CoordinateSystemVUH_Init(CoordinateSystemVUH* p_Val) { std::memset(p_Val, 0, sizeof(*p_Val)); }

SDKReturnCode CoreSdk_InitializeCoordinateSystemWithVUH(CoordinateSystemVUH, bool) {
  return SDKReturnCode_Success;
}

SDKReturnCode CoreSdk_LookForHosts(uint32_t, bool) { return SDKReturnCode_Success; }

SDKReturnCode CoreSdk_GetNumberOfAvailableHostsFound(uint32_t* n) {
  *n = 1;
  return SDKReturnCode_Success;
}

SDKReturnCode CoreSdk_GetAvailableHostsFound(ManusHost* hosts, const uint32_t n) {
  if (n < 1) return SDKReturnCode_InvalidArgument;
  std::memset(&hosts[0], 0, sizeof(ManusHost));
  std::strcpy(hosts[0].hostName, "stub-core");
  std::strcpy(hosts[0].ipAddress, "127.0.0.1");
  return SDKReturnCode_Success;
}

SDKReturnCode CoreSdk_ConnectToHost(ManusHost) {
  g_running = true;
  g_stream = std::thread(Stream);
  return SDKReturnCode_Success;
}

SDKReturnCode CoreSdk_RegisterCallbackForErgonomicsStream(ErgonomicsStreamCallback_t cb) {
  g_ergonomics = cb;
  return SDKReturnCode_Success;
}

SDKReturnCode CoreSdk_RegisterCallbackForOnDisconnect(DisconnectedFromCoreCallback_t) {
  return SDKReturnCode_Success;
}

}  // extern "C"
