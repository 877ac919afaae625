// lima_manus_bridge: Manus gloves -> the toolkit's glove datagrams (teleop/manus_protocol.py).
//
// The Manus SDK is C++ only and has no network output of its own, so this program runs next to Manus
// Core, subscribes to the SDK's ergonomics stream (20 joint angles per hand, degrees) and sends one
// 100-byte UDP datagram per hand and sample to the host that runs `lima-teleop record --operator live`
// (or `lima-teleop link-send`), which receives them with teleop/manus_receiver.py.
//
//   lima_manus_bridge [--to HOST:PORT] [--left-glove-id ID] [--right-glove-id ID] [--remote]
//                     [--samples N]
//
// --to        where the datagrams go (default 127.0.0.1:9760, the receiver's default)
// --left-glove-id / --right-glove-id
//             which glove is which hand; without them a glove's side is the half of its ergonomics
//             data the SDK fills (Left* for a left glove, Right* for a right one)
// --remote    look for Manus Core on the network too, not only on this machine
// --samples N exit after sending N datagrams (tests); default: run until Ctrl-C
//
// Time stamps are this host's steady clock in ns (the protocol's "bridge clock"). Sequence numbers
// count per hand, so the receiver sees dropped samples as gaps. When Manus Core disconnects, each hand
// is sent once as invalid, so the rig holds that hand instead of following a stale pose.
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#ifdef _WIN32
#include <winsock2.h>
#include <ws2tcpip.h>
using socket_t = SOCKET;
#else
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>
using socket_t = int;
#endif

#include "ManusSDK.h"
#include "glove_datagram.hpp"

namespace {

struct Options {
  std::string host = "127.0.0.1";
  int port = 9760;
  long left_id = -1;
  long right_id = -1;
  bool remote = false;
  long samples = -1;
};

struct Bridge {
  socket_t sock{};
  sockaddr_in to{};
  Options options;
  std::mutex mutex;  // the SDK's callbacks may come from more than one thread
  std::uint32_t seq[2] = {0, 0};
  std::array<float, lima::kGloveAngles> last[2]{};
  bool seen[2] = {false, false};
  std::atomic<long> sent{0};
  std::atomic<long> unknown_side{0};
};

Bridge g_bridge;
std::atomic<bool> g_stop{false};

std::uint64_t NowNs() {
  return static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                        std::chrono::steady_clock::now().time_since_epoch())
                                        .count());
}

void Send(lima::Side side, bool valid, const std::array<float, lima::kGloveAngles>& angles) {
  // with g_bridge.mutex held
  const int s = static_cast<int>(side);
  lima::GloveSample sample;
  sample.seq = g_bridge.seq[s]++;
  sample.device_t_ns = NowNs();
  sample.side = side;
  sample.valid = valid;
  sample.angles_deg = angles;
  std::array<std::uint8_t, lima::kDatagramSize> buf{};
  lima::EncodeGloveSample(sample, buf);
  sendto(g_bridge.sock, reinterpret_cast<const char*>(buf.data()), static_cast<int>(buf.size()), 0,
         reinterpret_cast<const sockaddr*>(&g_bridge.to), sizeof(g_bridge.to));
  const long n = ++g_bridge.sent;
  if (g_bridge.options.samples > 0 && n >= g_bridge.options.samples) g_stop = true;
}

bool HalfFilled(const ErgonomicsData& d, int first) {
  for (std::size_t j = 0; j < lima::kGloveAngles; ++j)
    if (d.data[first + static_cast<int>(j)] != 0.0f) return true;
  return false;
}

void OnErgonomics(const ErgonomicsStream* const stream) {
  std::lock_guard<std::mutex> lock(g_bridge.mutex);
  for (std::uint32_t i = 0; i < stream->dataCount && i < MAX_NUMBER_OF_ERGONOMICS_DATA; ++i) {
    const ErgonomicsData& d = stream->data[i];
    if (d.isUserID || g_stop) continue;  // a user's combined data: the per-glove entries carry it
    lima::Side side;
    const long id = static_cast<long>(d.id);
    if (id == g_bridge.options.left_id) {
      side = lima::Side::kLeft;
    } else if (id == g_bridge.options.right_id) {
      side = lima::Side::kRight;
    } else if (g_bridge.options.left_id >= 0 || g_bridge.options.right_id >= 0) {
      ++g_bridge.unknown_side;  // ids were given and this is neither
      continue;
    } else if (HalfFilled(d, ErgonomicsDataType_LeftFingerThumbMCPSpread)) {
      side = lima::Side::kLeft;
    } else if (HalfFilled(d, ErgonomicsDataType_RightFingerThumbMCPSpread)) {
      side = lima::Side::kRight;
    } else {
      ++g_bridge.unknown_side;
      continue;
    }
    const int first = side == lima::Side::kLeft ? ErgonomicsDataType_LeftFingerThumbMCPSpread
                                                 : ErgonomicsDataType_RightFingerThumbMCPSpread;
    std::array<float, lima::kGloveAngles> angles{};
    for (std::size_t j = 0; j < lima::kGloveAngles; ++j) angles[j] = d.data[first + static_cast<int>(j)];
    const int s = static_cast<int>(side);
    g_bridge.last[s] = angles;
    g_bridge.seen[s] = true;
    Send(side, true, angles);
  }
}

void OnDisconnect(const ManusHost* const) {
  std::lock_guard<std::mutex> lock(g_bridge.mutex);
  std::fprintf(stderr, "lima_manus_bridge: Manus Core disconnected; gloves sent as invalid\n");
  for (int s = 0; s < 2; ++s)
    if (g_bridge.seen[s]) Send(static_cast<lima::Side>(s), false, g_bridge.last[s]);
}

[[noreturn]] void Usage(const char* why) {
  std::fprintf(stderr,
               "lima_manus_bridge: %s\nusage: lima_manus_bridge [--to HOST:PORT] [--left-glove-id ID] "
               "[--right-glove-id ID] [--remote] [--samples N]\n",
               why);
  std::exit(2);
}

long ParseLong(const char* text, const char* what) {
  char* end = nullptr;
  const long v = std::strtol(text, &end, 10);
  if (end == text || *end != '\0' || v < 0) Usage(what);
  return v;
}

Options Parse(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* what) -> const char* {
      if (i + 1 >= argc) Usage(what);
      return argv[++i];
    };
    if (a == "--to") {
      const std::string to = value("--to needs HOST:PORT");
      const auto colon = to.rfind(':');
      if (colon == std::string::npos || colon == 0) Usage("--to must be HOST:PORT");
      o.host = to.substr(0, colon);
      o.port = static_cast<int>(ParseLong(to.c_str() + colon + 1, "--to: bad port"));
      if (o.port < 1 || o.port > 65535) Usage("--to: the port must be in 1..65535");
    } else if (a == "--left-glove-id") {
      o.left_id = ParseLong(value("--left-glove-id needs an id"), "--left-glove-id: bad id");
    } else if (a == "--right-glove-id") {
      o.right_id = ParseLong(value("--right-glove-id needs an id"), "--right-glove-id: bad id");
    } else if (a == "--remote") {
      o.remote = true;
    } else if (a == "--samples") {
      o.samples = ParseLong(value("--samples needs a count"), "--samples: bad count");
    } else if (a == "--help" || a == "-h") {
      Usage("the Manus ergonomics stream as LiMA glove datagrams");
    } else {
      Usage(("unknown option " + a).c_str());
    }
  }
  if (o.left_id >= 0 && o.left_id == o.right_id) Usage("the left and right glove ids are the same");
  return o;
}

bool Ok(SDKReturnCode rc, const char* what) {
  if (rc == SDKReturnCode_Success) return true;
  std::fprintf(stderr, "lima_manus_bridge: %s failed (SDKReturnCode %d)\n", what, static_cast<int>(rc));
  return false;
}

}  // namespace

int main(int argc, char** argv) {
  g_bridge.options = Parse(argc, argv);
#ifdef _WIN32
  WSADATA wsa;
  if (WSAStartup(MAKEWORD(2, 2), &wsa) != 0) Usage("WSAStartup failed");
#endif
  g_bridge.sock = socket(AF_INET, SOCK_DGRAM, 0);
  g_bridge.to.sin_family = AF_INET;
  g_bridge.to.sin_port = htons(static_cast<std::uint16_t>(g_bridge.options.port));
  if (inet_pton(AF_INET, g_bridge.options.host.c_str(), &g_bridge.to.sin_addr) != 1)
    Usage("--to: HOST must be an IPv4 address");
  std::signal(SIGINT, [](int) { g_stop = true; });
  std::signal(SIGTERM, [](int) { g_stop = true; });

  if (!Ok(CoreSdk_InitializeCore(), "CoreSdk_InitializeCore")) return 1;
  CoordinateSystemVUH vuh;
  CoordinateSystemVUH_Init(&vuh);
  vuh.view = AxisView_ZFromViewer;
  vuh.up = AxisPolarity_PositiveY;
  vuh.handedness = Side_Right;
  vuh.unitScale = 1.0f;
  if (!Ok(CoreSdk_InitializeCoordinateSystemWithVUH(vuh, true), "setting the coordinate system")) return 1;
  if (!Ok(CoreSdk_RegisterCallbackForErgonomicsStream(OnErgonomics), "registering the ergonomics stream") ||
      !Ok(CoreSdk_RegisterCallbackForOnDisconnect(OnDisconnect), "registering the disconnect callback"))
    return 1;
  if (!Ok(CoreSdk_LookForHosts(1, !g_bridge.options.remote), "looking for Manus Core")) return 1;
  std::uint32_t n_hosts = 0;
  if (!Ok(CoreSdk_GetNumberOfAvailableHostsFound(&n_hosts), "counting hosts")) return 1;
  if (n_hosts == 0) {
    std::fprintf(stderr, "lima_manus_bridge: no Manus Core found%s\n",
                 g_bridge.options.remote ? "" : " on this machine (--remote looks on the network)");
    return 1;
  }
  std::vector<ManusHost> hosts(n_hosts);
  if (!Ok(CoreSdk_GetAvailableHostsFound(hosts.data(), n_hosts), "listing hosts")) return 1;
  if (!Ok(CoreSdk_ConnectToHost(hosts[0]), "connecting to Manus Core")) return 1;
  std::fprintf(stderr, "lima_manus_bridge: connected to %s (%s); sending to %s:%d\n", hosts[0].hostName,
               hosts[0].ipAddress, g_bridge.options.host.c_str(), g_bridge.options.port);

  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  CoreSdk_ShutDown();
  std::fprintf(stderr, "lima_manus_bridge: sent %ld datagrams (%ld samples of no known hand)\n",
               g_bridge.sent.load(), g_bridge.unknown_side.load());
#ifdef _WIN32
  closesocket(g_bridge.sock);
  WSACleanup();
#else
  close(g_bridge.sock);
#endif
  return 0;
}
