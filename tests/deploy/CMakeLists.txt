# deploy/: `waymarkd --health-check` against a real TLS server
# (deploy.health_probe), the Kubernetes manifests and the compose file, parsed by kubectl
# offline and checked for consistency (deploy.manifests), and the container
# image built from this build's binaries and run with podman (deploy.image;
# skipped, saying so, when podman is not installed).
add_test(NAME deploy.health_probe
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/health_probe_test.sh $<TARGET_FILE:waymarkd>)
set_tests_properties(deploy.health_probe PROPERTIES TIMEOUT 120)
add_test(NAME deploy.manifests
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_manifests.py
                 ${PROJECT_SOURCE_DIR}/deploy $<TARGET_FILE:waymarkd>)
set_tests_properties(deploy.manifests PROPERTIES TIMEOUT 120)
add_test(NAME deploy.image
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/image_test.sh ${PROJECT_SOURCE_DIR}
                 ${PROJECT_BINARY_DIR})
# A first run makes the Debian base with debootstrap (minutes); later runs
# reuse the cached root under build/image/.
set_tests_properties(deploy.image PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 1500)
