// A stand-in for the Manus SDK's ManusSDK.h: it declares exactly the functions and types the bridge
// uses, under the names, parameter lists and struct fields the SDK documents (Manus Core SDK 2.x, C API),
// so that the bridge compiles in CI where the SDK (licensed, downloaded per lab) cannot be. Enumerator
// values the bridge does not depend on are not the SDK's; the ergonomics indices are (each hand's 20
// angles, thumb to pinky, MCP spread then MCP, PIP and DIP stretch; left hand first).
#pragma once

#include <cstdint>

extern "C" {

typedef enum SDKReturnCode {
  SDKReturnCode_Success = 0,
  SDKReturnCode_Error,
  SDKReturnCode_InvalidArgument,
  SDKReturnCode_NotConnected,
} SDKReturnCode;

typedef enum Side { Side_Invalid = 0, Side_Left, Side_Right } Side;
typedef enum AxisView { AxisView_Invalid = 0, AxisView_ZFromViewer } AxisView;
typedef enum AxisPolarity { AxisPolarity_Invalid = 0, AxisPolarity_PositiveY } AxisPolarity;

typedef enum ErgonomicsDataType {
  ErgonomicsDataType_LeftFingerThumbMCPSpread = 0,
  ErgonomicsDataType_RightFingerThumbMCPSpread = 20,
  ErgonomicsDataType_MAX_SIZE = 40,
} ErgonomicsDataType;

#define MAX_NUMBER_OF_ERGONOMICS_DATA 32
#define MAX_NUM_CHARS_IN_HOST_NAME 256
#define MAX_NUM_CHARS_IN_IP_ADDRESS 40
#define MAX_NUM_CHARS_IN_VERSION 16

typedef struct ManusTimestamp {
  uint64_t time;
} ManusTimestamp;

typedef struct Version {
  uint32_t major;
  uint32_t minor;
  uint32_t patch;
  char label[MAX_NUM_CHARS_IN_VERSION];
  char sha[MAX_NUM_CHARS_IN_VERSION];
  char tag[MAX_NUM_CHARS_IN_VERSION];
} Version;

typedef struct ManusHost {
  char hostName[MAX_NUM_CHARS_IN_HOST_NAME];
  char ipAddress[MAX_NUM_CHARS_IN_IP_ADDRESS];
  Version manusCoreVersion;
} ManusHost;

typedef struct CoordinateSystemVUH {
  AxisView view;
  AxisPolarity up;
  Side handedness;
  float unitScale;
} CoordinateSystemVUH;

typedef struct ErgonomicsData {
  uint32_t id;  // the glove's id (or the user's, with isUserID)
  bool isUserID;
  float data[ErgonomicsDataType_MAX_SIZE];  // degrees
} ErgonomicsData;

typedef struct ErgonomicsStream {
  ManusTimestamp publishTime;
  ErgonomicsData data[MAX_NUMBER_OF_ERGONOMICS_DATA];
  uint32_t dataCount;
} ErgonomicsStream;

typedef void (*ErgonomicsStreamCallback_t)(const ErgonomicsStream* const p_Ergonomics);
typedef void (*DisconnectedFromCoreCallback_t)(const ManusHost* const p_Host);

SDKReturnCode CoreSdk_InitializeCore(void);
SDKReturnCode CoreSdk_ShutDown(void);
void CoordinateSystemVUH_Init(CoordinateSystemVUH* p_Val);
SDKReturnCode CoreSdk_InitializeCoordinateSystemWithVUH(CoordinateSystemVUH p_CoordinateSystem,
                                                        bool p_UseWorldCoordinates);
SDKReturnCode CoreSdk_LookForHosts(uint32_t p_WaitSeconds, bool p_LoopbackOnly);
SDKReturnCode CoreSdk_GetNumberOfAvailableHostsFound(uint32_t* p_NumberOfAvailableHostsFound);
SDKReturnCode CoreSdk_GetAvailableHostsFound(ManusHost* p_AvailableHostsFound,
                                             const uint32_t p_NumberOfHostsThatFitInArray);
SDKReturnCode CoreSdk_ConnectToHost(ManusHost p_Host);
SDKReturnCode CoreSdk_RegisterCallbackForErgonomicsStream(ErgonomicsStreamCallback_t p_Callback);
SDKReturnCode CoreSdk_RegisterCallbackForOnDisconnect(DisconnectedFromCoreCallback_t p_Callback);

}  // extern "C"
