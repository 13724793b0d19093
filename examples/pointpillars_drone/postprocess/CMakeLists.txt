# Post-processing of the PointPillars drone detector's head outputs: anchors, the box coder,
# rotated BEV / 3D IoU, score threshold and greedy BEV NMS (docs/postprocess.md).
# Header-only, C++17, standard library only.
#
# Target: pointpillars_postprocess (INTERFACE), alias pointpillars::postprocess.
add_library(pointpillars_postprocess INTERFACE)
add_library(pointpillars::postprocess ALIAS pointpillars_postprocess)
target_include_directories(pointpillars_postprocess INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_features(pointpillars_postprocess INTERFACE cxx_std_17)
# Decoding follows ppdrone's float64 arithmetic term by term: no fused multiply-add.
target_compile_options(pointpillars_postprocess INTERFACE $<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off>)
