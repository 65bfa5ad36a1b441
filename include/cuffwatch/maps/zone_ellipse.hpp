// The ellipse of one safety zone on a PE × SE slice, in degrees, and the exact geometry the controllers need
// on it: membership, and the closest point of its contour to a pose with the signed distance.
#pragma once

namespace cuffwatch::maps {

struct ZoneEllipse {
  double centre_pe_deg = 0.0;
  double centre_se_deg = 0.0;
  double semi_axis_a_deg = 1.0;  // along `angle_deg`; a >= b once normalised
  double semi_axis_b_deg = 1.0;  // perpendicular to it
  double angle_deg = 0.0;        // from the +PE axis towards +SE, in (-90, 90]
};

// (u/a)² + (v/b)² in the ellipse's own frame: < 1 strictly inside (the seed's strict membership test),
// 1 on the contour.
double ellipse_level(const ZoneEllipse& e, double pe_deg, double se_deg);
inline bool inside(const ZoneEllipse& e, double pe_deg, double se_deg) { return ellipse_level(e, pe_deg, se_deg) < 1.0; }

// Swaps axes and wraps the angle so that a >= b and angle in (-90, 90]; the same set of poses.
ZoneEllipse normalised(ZoneEllipse e);

struct ContourPoint {
  double pe_deg = 0.0;
  double se_deg = 0.0;
  double signed_distance_deg = 0.0;  // Euclidean in (PE, SE) degrees; negative inside the zone
};

// The exact closest point of the ellipse's contour to (pe, se): the 1-D root of Eberly's secular equation
// (monotone Newton to machine precision), not a search over the contour. On a symmetry axis both mirror points are
// equally close; the one on the + side of the ellipse's frame is returned (never the axis itself — the
// seed's sign(0) bug). Throws common::Error if an axis is not positive and finite.
ContourPoint closest_contour_point(const ZoneEllipse& e, double pe_deg, double se_deg);

}  // namespace cuffwatch::maps
