// A Delaunay triangulation of scattered (x, y, z) points and the piecewise-linear function over
// it, the way VECTO interpolates an engine's fuel map (VectoCore/Utils/DelaunayMap.cs):
//  - x and y are first normalised to [0, 1] by their ranges, so the triangulation does not
//    depend on the units (rpm against N*m, or rad/s against N*m, give the same triangles);
//  - the triangulation is Bowyer-Watson (points inserted one by one into a super-triangle);
//  - inside a triangle the value is linear (barycentric) in the three corners' z;
//  - outside the convex hull the value is VECTO's extrapolation (Extrapolate() below).
// VECTO's super-triangle is (-1,-1), (4,-1), (-1,4) in the normalised square, small enough
// that thin triangles along the hull can be lost; this one is 10^4 times larger, so the
// triangles cover the whole convex hull (DelaunayMap::CoversConvexHull() checks it). Where
// four or more points lie on one circle (a rectangular grid) the Delaunay triangulation is not
// unique and the diagonal chosen can differ from VECTO's.
//
// A DelaunayMap is immutable after Triangulate() and safe to share between threads.
#ifndef RPL_FLEET_SIM_DELAUNAY_H_
#define RPL_FLEET_SIM_DELAUNAY_H_

#include <array>
#include <optional>
#include <vector>

#include "absl/status/statusor.h"

namespace rpl::fleet_sim {

class DelaunayMap {
 public:
  struct Point {
    double x = 0, y = 0, z = 0;
  };

  // Triangulates `points`. Errors (InvalidArgument): fewer than 3 points, a non-finite
  // coordinate, two points with the same (x, y) (the message names both indices), all points
  // on one line. Internal if the floating-point insertion breaks the triangulation's invariant
  // (as VECTO checks it: 2n - 2 - 3 triangles after n points), which no input has shown.
  static absl::StatusOr<DelaunayMap> Triangulate(const std::vector<Point>& points);

  // The linear interpolation at (x, y) inside the triangle that holds it; nullopt outside the
  // triangulated area (the convex hull). Points on an edge or a corner count as inside.
  std::optional<double> Interpolate(double x, double y) const;

  // VECTO's extrapolation for a point outside the hull (DelaunayMap.Extrapolate): take the
  // hull corner N nearest to (x, y) (in normalised units) and its two hull edges A->N and
  // N->B. If the point projects onto A->N before N, the value is A->N's linear value at the
  // projection; else if it projects onto N->B after N, N->B's value at the projection; else
  // (the wedge beyond the corner) z(N). So the value is constant along the outward normal of
  // the nearest edge. Inside the hull it gives the same kind of value from the nearest edge,
  // which is not the interpolation: use Evaluate().
  double Extrapolate(double x, double y) const;

  // Interpolate() inside the hull, Extrapolate() outside.
  double Evaluate(double x, double y) const;

  const std::vector<Point>& points() const { return points_; }
  // Corner indices into points(), counter-clockwise.
  const std::vector<std::array<int, 3>>& triangles() const { return triangles_; }
  // The hull's corners (every point on the triangulation's boundary, collinear ones
  // included), counter-clockwise.
  const std::vector<int>& hull() const { return hull_; }
  // Whether the triangles' total area equals the convex hull's (relative error 1e-9).
  bool CoversConvexHull() const;

 private:
  struct Tri {
    std::array<int, 3> v;
    // Barycentric set-up in normalised coordinates: for a query (u, v), l1 = a1*(u-u0) +
    // b1*(v-v0), l2 = a2*(u-u0) + b2*(v-v0), l0 = 1 - l1 - l2.
    double u0, v0, a1, b1, a2, b2;
    double umin, umax, vmin, vmax;  // bounding box, to skip most triangles quickly
  };
  double U(double x) const { return (x - x0_) * inv_sx_; }
  double V(double y) const { return (y - y0_) * inv_sy_; }

  std::vector<Point> points_;
  std::vector<double> u_, v_;  // normalised coordinates of points_
  double x0_ = 0, inv_sx_ = 1, y0_ = 0, inv_sy_ = 1;
  std::vector<std::array<int, 3>> triangles_;
  std::vector<Tri> tris_;
  std::vector<int> hull_;
};

}  // namespace rpl::fleet_sim

#endif  // RPL_FLEET_SIM_DELAUNAY_H_
