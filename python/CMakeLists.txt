# The Python package `nmpc`: python/nmpc/*.py and the extension module nmpc._nmpc, assembled in
# ${PROJECT_BINARY_DIR}/python/nmpc (PYTHONPATH=build/python imports it from the build tree) and
# installed into PREFIX/lib/python3.<minor>/dist-packages/nmpc (Debian's layout).
# NO_EXTRAS: no LTO (its serial link only warns) and no stripping.
pybind11_add_module(nmpc_python MODULE NO_EXTRAS src/nmpc_module.cpp)
set_target_properties(nmpc_python PROPERTIES OUTPUT_NAME _nmpc
  LIBRARY_OUTPUT_DIRECTORY ${NMPC_PYTHON_BUILD_DIR}/nmpc)
target_link_libraries(nmpc_python PRIVATE nmpc)
target_compile_definitions(nmpc_python PRIVATE NMPC_VERSION="${PROJECT_VERSION}")
nmpc_set_warnings(nmpc_python)

# The pure-Python part, copied next to the extension on every build.
file(GLOB NMPC_PY_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/nmpc/*.py ${CMAKE_CURRENT_SOURCE_DIR}/nmpc/*.pyi
     ${CMAKE_CURRENT_SOURCE_DIR}/nmpc/py.typed)
set(NMPC_PY_COPIES "")
foreach(f ${NMPC_PY_FILES})
  get_filename_component(n ${f} NAME)
  add_custom_command(OUTPUT ${NMPC_PYTHON_BUILD_DIR}/nmpc/${n}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${f} ${NMPC_PYTHON_BUILD_DIR}/nmpc/${n}
    DEPENDS ${f} VERBATIM)
  list(APPEND NMPC_PY_COPIES ${NMPC_PYTHON_BUILD_DIR}/nmpc/${n})
endforeach()
add_custom_target(nmpc_python_files ALL DEPENDS ${NMPC_PY_COPIES})
add_dependencies(nmpc_python nmpc_python_files)

# Installed: the package finds libnmpc through its RPATH, relative to itself.
set(NMPC_PYTHON_INSTALL_DIR lib/python${NMPC_PYTHON_VERSION}/dist-packages/nmpc)
file(RELATIVE_PATH _rel /p/${NMPC_PYTHON_INSTALL_DIR} /p/${CMAKE_INSTALL_LIBDIR})
set_target_properties(nmpc_python PROPERTIES INSTALL_RPATH "$ORIGIN/${_rel}")
install(TARGETS nmpc_python LIBRARY DESTINATION ${NMPC_PYTHON_INSTALL_DIR})
install(FILES ${NMPC_PY_FILES} DESTINATION ${NMPC_PYTHON_INSTALL_DIR})
