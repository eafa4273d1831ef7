# A separate project that uses the installed nmpc package: find_package(nmpc) -> nmpc::nmpc.
cmake_minimum_required(VERSION 3.20)
project(nmpc_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(nmpc REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE nmpc::nmpc)
