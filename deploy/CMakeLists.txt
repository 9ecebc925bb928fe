# Install rules for the files beside the binaries: `cmake --install build [--prefix /usr/local]`
# puts the unit, the sysusers entry, the example configuration and the README in the usual places.
configure_file(cell-server.service "${CMAKE_CURRENT_BINARY_DIR}/cell-server.service" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/cell-server.service"
  DESTINATION lib/systemd/system)
install(FILES sysusers-cell-server.conf RENAME cell-server.conf
  DESTINATION lib/sysusers.d)
install(FILES cell-server.toml mock-cell.toml DESTINATION ${CMAKE_INSTALL_SYSCONFDIR}/cell-server)
install(FILES "${PROJECT_SOURCE_DIR}/README.md" DESTINATION ${CMAKE_INSTALL_DOCDIR})
