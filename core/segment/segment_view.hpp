#pragma once
// Pictures of segmented scans: a top view coloured by label, shaded by
// height, for docs and quick looks.
#include <array>
#include <cstdint>

#include "cloud/point_cloud.hpp"
#include "common/png.hpp"
#include "segment/segment.hpp"

namespace waymark::segment {

// Display colour of a label (ground grey, water blue, wall orange, overhead
// red, vegetation green, noise magenta, object light blue, unlabelled dark).
std::array<std::uint8_t, 3> label_colour(Label label);

// Looking down on the scan's own frame: +x (forward) up in the image, +y
// (left) to the left, `half_extent_m` from the centre to each edge.
RgbImage render_labels_top_view(const PointCloud& cloud, const SegmentResult& result,
                                double half_extent_m, int size_px);

}  // namespace waymark::segment
