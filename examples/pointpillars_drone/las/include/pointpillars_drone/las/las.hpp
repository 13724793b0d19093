// The LAS reader, writer and summary of the PointPillars drone example, in one include.
// Namespace scatterconv::las. Example code: the scatterconv library never includes it.
#pragma once

#include "pointpillars_drone/las/reader.hpp"
#include "pointpillars_drone/las/summary.hpp"
#include "pointpillars_drone/las/types.hpp"
#include "pointpillars_drone/las/writer.hpp"
