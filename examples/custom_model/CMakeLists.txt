# A separate project that uses the installed nmpc package: find_package(nmpc) -> nmpc::nmpc.
cmake_minimum_required(VERSION 3.20)
project(nmpc_custom_model LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(nmpc REQUIRED)
add_executable(custom_model main.cpp)
target_link_libraries(custom_model PRIVATE nmpc::nmpc)
