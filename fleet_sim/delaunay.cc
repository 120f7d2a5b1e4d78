#include "fleet_sim/delaunay.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace rpl::fleet_sim {
namespace {

// Half the side of the super-triangle in normalised units (the points lie in [0, 1]^2).
constexpr double kSuperSize = 1e4;
// Tolerance of the point-in-triangle test, in barycentric units.
constexpr double kInsideTolerance = 1e-12;

struct Xy {
  double u, v;
};

// Twice the signed area of (a, b, c): > 0 counter-clockwise.
double Orient(const Xy& a, const Xy& b, const Xy& c) {
  return (b.u - a.u) * (c.v - a.v) - (b.v - a.v) * (c.u - a.u);
}

// > 0 if d lies strictly inside the circumcircle of the counter-clockwise triangle (a, b, c).
double InCircle(const Xy& a, const Xy& b, const Xy& c, const Xy& d) {
  const double adx = a.u - d.u, ady = a.v - d.v;
  const double bdx = b.u - d.u, bdy = b.v - d.v;
  const double cdx = c.u - d.u, cdy = c.v - d.v;
  const double ad = adx * adx + ady * ady;
  const double bd = bdx * bdx + bdy * bdy;
  const double cd = cdx * cdx + cdy * cdy;
  return adx * (bdy * cd - bd * cdy) - ady * (bdx * cd - bd * cdx) + ad * (bdx * cdy - bdy * cdx);
}

// Area of the convex hull of `p` (Andrew's monotone chain).
double ConvexHullArea(std::vector<Xy> p) {
  std::sort(p.begin(), p.end(),
            [](const Xy& a, const Xy& b) { return a.u < b.u || (a.u == b.u && a.v < b.v); });
  std::vector<Xy> h(2 * p.size());
  size_t k = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && Orient(h[k - 2], h[k - 1], p[i]) <= 0) --k;
    h[k++] = p[i];
  }
  for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && Orient(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  double area2 = 0;
  for (size_t i = 0; i + 1 < k; ++i) area2 += h[i].u * h[i + 1].v - h[i + 1].u * h[i].v;
  return 0.5 * area2;
}

// At least 3 points, all finite, no two at the same (x, y); InvalidArgument naming them.
absl::Status CheckPoints(const std::vector<DelaunayMap::Point>& points) {
  const int n = static_cast<int>(points.size());
  if (n < 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("a triangulation needs at least 3 points, got ", n));
  }
  for (int i = 0; i < n; ++i) {
    const DelaunayMap::Point& p = points[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      return absl::InvalidArgumentError(absl::StrCat("point ", i, " is not finite"));
    }
  }
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    return points[a].x < points[b].x || (points[a].x == points[b].x && points[a].y < points[b].y);
  });
  for (int k = 1; k < n; ++k) {
    const DelaunayMap::Point& a = points[order[k - 1]];
    const DelaunayMap::Point& b = points[order[k]];
    if (a.x == b.x && a.y == b.y) {
      int i = std::min(order[k - 1], order[k]), j = std::max(order[k - 1], order[k]);
      return absl::InvalidArgumentError(
          absl::StrCat("points ", i, " and ", j, " have the same (x, y) = (", a.x, ", ", a.y, ")"));
    }
  }

  return absl::OkStatus();
}

// Bowyer-Watson over the normalised points q[0..n-1], whose super-triangle's corners are
// q[n], q[n + 1], q[n + 2]: the triangles, the super-triangle's among them.
absl::StatusOr<std::vector<std::array<int, 3>>> BowyerWatson(const std::vector<Xy>& q, int n) {
  // Every triangle whose circumcircle holds the new point is removed; the
  // hole's boundary edges are joined to the point.
  std::vector<std::array<int, 3>> tris = {{n, n + 1, n + 2}};
  std::vector<std::array<int, 3>> kept;
  std::map<std::pair<int, int>, int> edge_count;
  std::vector<std::pair<int, int>> edges;
  for (int k = 0; k < n; ++k) {
    const Xy& p = q[k];
    kept.clear();
    edges.clear();
    edge_count.clear();
    for (const auto& t : tris) {
      if (InCircle(q[t[0]], q[t[1]], q[t[2]], p) > 0) {
        for (int e = 0; e < 3; ++e) {
          int a = t[e], b = t[(e + 1) % 3];
          edges.push_back({a, b});
          ++edge_count[{std::min(a, b), std::max(a, b)}];
        }
      } else {
        kept.push_back(t);
      }
    }
    for (const auto& [a, b] : edges) {
      if (edge_count[{std::min(a, b), std::max(a, b)}] != 1) continue;
      if (!(Orient(q[a], q[b], p) > 0)) {
        return absl::InternalError(absl::StrCat("triangulation failed inserting point ", k,
                                                ": a degenerate triangle (rounding)"));
      }
      kept.push_back({a, b, k});
    }
    tris.swap(kept);
    // m = 2n - 2 - h with n = k + 1 + 3 points and h = 3 (the super-triangle) on the hull.
    if (static_cast<int>(tris.size()) != 2 * (k + 1 + 3) - 2 - 3) {
      return absl::InternalError(absl::StrCat("triangulation failed inserting point ", k, ": ",
                                              tris.size(), " triangles, expected ",
                                              2 * (k + 1 + 3) - 2 - 3));
    }
  }

  return tris;
}

// The boundary of a triangulation: the edges of exactly one triangle, chained
// counter-clockwise; Internal when they do not make one closed line.
absl::StatusOr<std::vector<int>> Boundary(const std::vector<std::array<int, 3>>& triangles) {
  std::map<std::pair<int, int>, int> edge_count;
  std::vector<int> hull;
  for (const auto& t : triangles) {
    for (int e = 0; e < 3; ++e) {
      int a = t[e], b = t[(e + 1) % 3];
      ++edge_count[{std::min(a, b), std::max(a, b)}];
    }
  }
  std::map<int, int> next;
  for (const auto& t : triangles) {
    for (int e = 0; e < 3; ++e) {
      int a = t[e], b = t[(e + 1) % 3];
      if (edge_count[{std::min(a, b), std::max(a, b)}] != 1) continue;
      if (!next.emplace(a, b).second) {
        return absl::InternalError(
            absl::StrCat("triangulation failed: the boundary touches itself at point ", a));
      }
    }
  }
  int start = next.begin()->first, v = start;
  do {
    hull.push_back(v);
    auto it = next.find(v);
    if (it == next.end() || hull.size() > next.size()) {
      return absl::InternalError("triangulation failed: the boundary is not one closed line");
    }
    v = it->second;
  } while (v != start);
  if (hull.size() != next.size()) {
    return absl::InternalError("triangulation failed: the boundary is not one closed line");
  }
  return hull;
}

}  // namespace

absl::StatusOr<DelaunayMap> DelaunayMap::Triangulate(const std::vector<Point>& points) {
  RETURN_IF_ERROR(CheckPoints(points));
  const int n = static_cast<int>(points.size());

  DelaunayMap m;
  m.points_ = points;
  double xmin = points[0].x, xmax = xmin, ymin = points[0].y, ymax = ymin;
  for (const Point& p : points) {
    xmin = std::min(xmin, p.x);
    xmax = std::max(xmax, p.x);
    ymin = std::min(ymin, p.y);
    ymax = std::max(ymax, p.y);
  }
  const absl::Status collinear =
      absl::InvalidArgumentError("all points lie on one line: nothing to triangulate");
  if (!(xmax - xmin > 0) || !(ymax - ymin > 0)) return collinear;
  m.x0_ = xmin;
  m.y0_ = ymin;
  m.inv_sx_ = 1.0 / (xmax - xmin);
  m.inv_sy_ = 1.0 / (ymax - ymin);
  if (!std::isfinite(m.inv_sx_) || !std::isfinite(m.inv_sy_)) return collinear;

  // Normalised coordinates; the super-triangle's corners are n, n + 1, n + 2.
  std::vector<Xy> q(n + 3);
  for (int i = 0; i < n; ++i) {
    q[i] = {m.U(points[i].x), m.V(points[i].y)};
    m.u_.push_back(q[i].u);
    m.v_.push_back(q[i].v);
  }
  // Collinear: every point within 1e-12 (normalised) of the line from point 0 to the point
  // farthest from it.
  int far = 0;
  double far_d2 = 0, max_dist = 0;
  for (int i = 1; i < n; ++i) {
    const double du = q[i].u - q[0].u, dv = q[i].v - q[0].v;
    if (du * du + dv * dv > far_d2) {
      far_d2 = du * du + dv * dv;
      far = i;
    }
  }
  for (int i = 1; i < n; ++i) {
    max_dist = std::max(max_dist, std::abs(Orient(q[0], q[far], q[i])) / std::sqrt(far_d2));
  }
  if (!(max_dist > 1e-12)) return collinear;
  q[n] = {-kSuperSize, -kSuperSize};
  q[n + 1] = {3 * kSuperSize, -kSuperSize};
  q[n + 2] = {-kSuperSize, 3 * kSuperSize};

  using Triangles = std::vector<std::array<int, 3>>;
  ASSIGN_OR_RETURN(const Triangles tris, BowyerWatson(q, n));

  for (const auto& t : tris) {
    if (t[0] >= n || t[1] >= n || t[2] >= n) continue;
    m.triangles_.push_back(t);
    const Xy &a = q[t[0]], &b = q[t[1]], &c = q[t[2]];
    const double e1u = b.u - a.u, e1v = b.v - a.v, e2u = c.u - a.u, e2v = c.v - a.v;
    const double det = e1u * e2v - e1v * e2u;
    m.tris_.push_back({t, a.u, a.v, e2v / det, -e2u / det, -e1v / det, e1u / det,
                       std::min({a.u, b.u, c.u}), std::max({a.u, b.u, c.u}),
                       std::min({a.v, b.v, c.v}), std::max({a.v, b.v, c.v})});
  }
  if (m.triangles_.empty()) return collinear;

  ASSIGN_OR_RETURN(m.hull_, Boundary(m.triangles_));
  return m;
}

std::optional<double> DelaunayMap::Interpolate(double x, double y) const {
  const double u = U(x), v = V(y);
  for (const Tri& t : tris_) {
    if (u < t.umin - kInsideTolerance || u > t.umax + kInsideTolerance ||
        v < t.vmin - kInsideTolerance || v > t.vmax + kInsideTolerance) {
      continue;
    }
    const double du = u - t.u0, dv = v - t.v0;
    const double l1 = t.a1 * du + t.b1 * dv;
    const double l2 = t.a2 * du + t.b2 * dv;
    if (l1 < -kInsideTolerance || l2 < -kInsideTolerance || l1 + l2 > 1 + kInsideTolerance) {
      continue;
    }
    // A corner's own value, exactly (the barycentric sum can be off by rounding there).
    for (int c : t.v) {
      if (u == u_[c] && v == v_[c]) return points_[c].z;
    }
    const double z0 = points_[t.v[0]].z;
    return z0 + l1 * (points_[t.v[1]].z - z0) + l2 * (points_[t.v[2]].z - z0);
  }
  return std::nullopt;
}

double DelaunayMap::Extrapolate(double x, double y) const {
  const double u = U(x), v = V(y);
  const int h = static_cast<int>(hull_.size());
  int k = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i < h; ++i) {
    const double du = u - u_[hull_[i]], dv = v - v_[hull_[i]];
    const double d2 = du * du + dv * dv;
    if (d2 < best) {
      best = d2;
      k = i;
    }
  }
  const int a = hull_[(k + h - 1) % h], nn = hull_[k], b = hull_[(k + 1) % h];
  // Position of the projection of (u, v) along the edge p -> r: 0 at p, 1 at r.
  auto along = [&](int p, int r) {
    const double eu = u_[r] - u_[p], ev = v_[r] - v_[p];
    return ((u - u_[p]) * eu + (v - v_[p]) * ev) / (eu * eu + ev * ev);
  };
  const double t1 = along(a, nn);
  if (t1 < 1) return points_[a].z + t1 * (points_[nn].z - points_[a].z);
  const double t2 = along(nn, b);
  if (t2 > 0) return points_[nn].z + t2 * (points_[b].z - points_[nn].z);
  return points_[nn].z;
}

double DelaunayMap::Evaluate(double x, double y) const {
  std::optional<double> z = Interpolate(x, y);
  return z ? *z : Extrapolate(x, y);
}

bool DelaunayMap::CoversConvexHull() const {
  std::vector<Xy> p(points_.size());
  for (size_t i = 0; i < p.size(); ++i) p[i] = {u_[i], v_[i]};
  double area = 0;
  for (const auto& t : triangles_) area += 0.5 * Orient(p[t[0]], p[t[1]], p[t[2]]);
  const double hull_area = ConvexHullArea(p);
  return std::abs(area - hull_area) <= 1e-9 * hull_area;
}

}  // namespace rpl::fleet_sim
