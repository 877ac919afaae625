# The Manus glove bridge: the Manus SDK's ergonomics stream -> the LMG1 UDP datagrams that
# teleop/manus_receiver.py reads (protocol: teleop/manus_protocol.py).
#
#   cmake -S bridges/manus -B build/manus -DMANUS_SDK_ROOT=/path/to/ManusSDK   # the lab's build
#   cmake -S bridges/manus -B build/manus                                      # CI: the stub SDK
#
# Without MANUS_SDK_ROOT the program is compiled against stub/ManusSDK.h, which declares exactly the SDK
# functions and types the bridge uses, and linked with stub/manus_sdk_stub.cpp, a stand-in that streams
# synthetic ergonomics data so that the datagrams can be tested against the Python receiver.
cmake_minimum_required(VERSION 3.16)
project(lima_manus_bridge CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT MSVC)
  add_compile_options(-Wall -Wextra -Werror)
endif()

set(MANUS_SDK_ROOT "" CACHE PATH "the Manus SDK folder (include/ and lib/); empty: the stub SDK")
find_package(Threads REQUIRED)

add_library(glove_datagram STATIC src/glove_datagram.cpp)
target_include_directories(glove_datagram PUBLIC src)

if(MANUS_SDK_ROOT)
  find_library(MANUS_SDK_LIB NAMES ManusSDK_Integrated ManusSDK PATHS "${MANUS_SDK_ROOT}/lib" REQUIRED)
  set(MANUS_INCLUDE "${MANUS_SDK_ROOT}/include")
  set(MANUS_LINK "${MANUS_SDK_LIB}")
else()
  add_library(manus_sdk_stub STATIC stub/manus_sdk_stub.cpp)
  target_include_directories(manus_sdk_stub PUBLIC stub)
  target_link_libraries(manus_sdk_stub PUBLIC Threads::Threads)
  set(MANUS_INCLUDE "${CMAKE_CURRENT_SOURCE_DIR}/stub")
  set(MANUS_LINK manus_sdk_stub)
endif()

add_executable(lima_manus_bridge src/main.cpp)
target_include_directories(lima_manus_bridge PRIVATE "${MANUS_INCLUDE}")
target_link_libraries(lima_manus_bridge PRIVATE glove_datagram ${MANUS_LINK} Threads::Threads)
