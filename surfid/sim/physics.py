"""Contact physics of the spring-mounted pen on the scene's surfaces.

The model (quasi-static, evaluated at every sensor sample; details and
assumptions in ``docs/simulator.md``):

- The pen slides along z_S in its holder on a spring of stiffness
  ``tool.spring_constant`` (0.35 N/mm); unloaded, the centre of the tip ball
  is ``tool.free_length`` out along z_S. A compression ``c`` moves the ball
  towards the flange: ``tip = o_S + (free_length - c) z_S``. Beyond
  ``stroke`` the pen hits its end stop (``stop_stiffness``); at ``c = 0`` it
  rests on its outer stop. Laterally the pen is rigid.
- A surface pushes the ball with the normal force ``Fn = k_s * delta`` along
  its outward normal at the closest point (``delta``: the ball's penetration,
  ``tool.tip_radius`` minus the distance of its centre; ``k_s``: the
  surface's contact stiffness, in series with the spring).
- Coulomb friction ``-mu Fn s`` opposes the sliding velocity of the ball over
  the surface, regularised as ``s = v / sqrt(|v|^2 + v_eps^2)`` (``v_eps``
  small: ``slip_velocity``). The sliding velocity is that of the ball
  constrained to the surface: the pen-fixed point's velocity minus the
  compression rate along z_S that keeps the ball on the surface.
- The axial balance ``k c = -(sum of contact forces) . z_S`` fixes ``c``
  (solved by a safeguarded Newton iteration); the lateral part goes straight
  to the sensor. The sensor sees the sum of the contact forces, applied at
  the ball's contact points, with moments about the origin of S.

So lateral forces come out of the geometry: the normal's direction and the
friction, not the thesis' shortcut (``simplan.m`` copied the normal's
components into Fx, Fy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from surfid.fit.primitives import Cylinder, Plane
from surfid.robot.model import Tool
from surfid.sim.scene import AxialBounds, CapBounds, RectBounds, Scene, SceneSurface


@dataclass(frozen=True, slots=True, kw_only=True)
class PhysicsParams:
    """Parameters of the pen model that the robot file does not hold.

    Attributes
    ----------
    stroke : float
        Spring travel before the pen hits its end stop [m].
    stop_stiffness : float
        Stiffness of the end stop [N/m], added to the spring beyond ``stroke``.
    slip_velocity : float
        Regularising velocity of the friction law [m/s]: below it friction
        builds up linearly (no true sticking).
    """

    stroke: float = 0.030
    stop_stiffness: float = 1.0e5
    slip_velocity: float = 5.0e-4

    def __post_init__(self) -> None:
        for name in ("stroke", "stop_stiffness", "slip_velocity"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive number")

    def to_dict(self) -> dict[str, float]:
        """JSON-ready SI values."""
        return {"stroke": self.stroke, "stop_stiffness": self.stop_stiffness,
                "slip_velocity": self.slip_velocity}


# --------------------------------------------------------------------------
# scalar closest-point kernels (same results as SceneSurface.closest)


class _Kernel:
    """Closest point of one bounded surface to a point, in plain floats."""

    __slots__ = (
        "ax",
        "axial",
        "c",
        "cap",
        "cmax",
        "cyl",
        "d",
        "hl",
        "hu",
        "hv",
        "index",
        "k",
        "mu",
        "n",
        "off",
        "plane",
        "radius",
        "rect",
        "ref",
        "smax",
        "u",
        "v",
    )

    def __init__(self, index: int, s: SceneSurface) -> None:
        self.index = index
        self.k = s.stiffness
        self.mu = s.friction
        prim, b = s.primitive, s.bounds
        self.plane = isinstance(prim, Plane)
        self.cyl = isinstance(prim, Cylinder)
        self.rect = isinstance(b, RectBounds)
        self.axial = isinstance(b, AxialBounds)
        self.cap = isinstance(b, CapBounds)
        if self.plane:
            self.n = tuple(float(x) for x in prim.normal)
            self.off = prim.offset
            if self.rect:
                n = self.n
                u = tuple(float(x) for x in b.u_axis)
                self.u = u
                self.v = (n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2],
                          n[0] * u[1] - n[1] * u[0])
                self.c = tuple(float(x) for x in b.center)
                self.hu, self.hv = b.half_size
        elif self.cyl:
            self.d = tuple(float(x) for x in prim.axis_direction)
            self.ref = tuple(float(x) for x in (b.center if self.axial else prim.axis_point))
            self.radius = prim.radius
            self.hl = b.half_length if self.axial else math.inf
        else:
            self.ref = tuple(float(x) for x in prim.center)
            self.radius = prim.radius
            if self.cap:
                self.ax = tuple(float(x) for x in b.axis)
                self.cmax = math.cos(b.half_angle)
                self.smax = math.sin(b.half_angle)

    def near(self, x: float, y: float, z: float) -> float:
        """Signed distance [m] to the unbounded primitive (a cheap pre-filter)."""
        if self.plane:
            n = self.n
            return n[0] * x + n[1] * y + n[2] * z - self.off
        ref = self.ref
        wx, wy, wz = x - ref[0], y - ref[1], z - ref[2]
        if self.cyl:
            d = self.d
            s = wx * d[0] + wy * d[1] + wz * d[2]
            wx, wy, wz = wx - s * d[0], wy - s * d[1], wz - s * d[2]
        return math.sqrt(wx * wx + wy * wy + wz * wz) - self.radius

    def closest(self, x: float, y: float, z: float):
        """``(distance, nx, ny, nz, qx, qy, qz, edge)``: see SceneSurface.closest.

        ``edge`` is True where the point lies beyond the bounds (the closest
        point is on the boundary).
        """
        if self.plane:
            n0, n1, n2 = self.n
            sd = n0 * x + n1 * y + n2 * z - self.off
            px, py, pz = x - sd * n0, y - sd * n1, z - sd * n2
            if not self.rect:
                return sd, n0, n1, n2, px, py, pz, False
            c, u, v = self.c, self.u, self.v
            wx, wy, wz = px - c[0], py - c[1], pz - c[2]
            a = wx * u[0] + wy * u[1] + wz * u[2]
            b = wx * v[0] + wy * v[1] + wz * v[2]
            ac = min(max(a, -self.hu), self.hu)
            bc = min(max(b, -self.hv), self.hv)
            if ac == a and bc == b:
                return sd, n0, n1, n2, px, py, pz, False
            if sd <= 0.0:
                return math.inf, n0, n1, n2, px, py, pz, True
            ex = c[0] + ac * u[0] + bc * v[0]
            ey = c[1] + ac * u[1] + bc * v[1]
            ez = c[2] + ac * u[2] + bc * v[2]
        elif self.cyl:
            d, ref, rad = self.d, self.ref, self.radius
            wx, wy, wz = x - ref[0], y - ref[1], z - ref[2]
            s = wx * d[0] + wy * d[1] + wz * d[2]
            rx, ry, rz = wx - s * d[0], wy - s * d[1], wz - s * d[2]
            rho = math.sqrt(rx * rx + ry * ry + rz * rz)
            if rho == 0.0:
                return -rad, 0.0, 0.0, 0.0, x, y, z, False
            e0, e1, e2 = rx / rho, ry / rho, rz / rho
            sc = min(max(s, -self.hl), self.hl)
            bx, by, bz = ref[0] + sc * d[0], ref[1] + sc * d[1], ref[2] + sc * d[2]
            ex, ey, ez = bx + rad * e0, by + rad * e1, bz + rad * e2
            if sc == s:
                return rho - rad, e0, e1, e2, ex, ey, ez, False
            if rho <= rad:
                return math.inf, e0, e1, e2, ex, ey, ez, True
            n0, n1, n2 = e0, e1, e2
        else:
            ref, rad = self.ref, self.radius
            wx, wy, wz = x - ref[0], y - ref[1], z - ref[2]
            rho = math.sqrt(wx * wx + wy * wy + wz * wz)
            if rho == 0.0:
                return -rad, 0.0, 0.0, 0.0, x, y, z, False
            e0, e1, e2 = wx / rho, wy / rho, wz / rho
            if not self.cap:
                return (rho - rad, e0, e1, e2, ref[0] + rad * e0, ref[1] + rad * e1,
                        ref[2] + rad * e2, False)
            ax = self.ax
            ca = e0 * ax[0] + e1 * ax[1] + e2 * ax[2]
            if ca >= self.cmax:
                return (rho - rad, e0, e1, e2, ref[0] + rad * e0, ref[1] + rad * e1,
                        ref[2] + rad * e2, False)
            if rho <= rad:
                return (math.inf, e0, e1, e2, ref[0] + rad * e0, ref[1] + rad * e1,
                        ref[2] + rad * e2, True)
            t0, t1, t2 = e0 - ca * ax[0], e1 - ca * ax[1], e2 - ca * ax[2]
            tn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            if tn > 0:
                t0, t1, t2 = t0 / tn, t1 / tn, t2 / tn
            r0 = self.cmax * ax[0] + self.smax * t0
            r1 = self.cmax * ax[1] + self.smax * t1
            r2 = self.cmax * ax[2] + self.smax * t2
            ex, ey, ez = ref[0] + rad * r0, ref[1] + rad * r1, ref[2] + rad * r2
            n0, n1, n2 = e0, e1, e2
        dx, dy, dz = x - ex, y - ey, z - ez
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dist > 0.0:
            return dist, dx / dist, dy / dist, dz / dist, ex, ey, ez, True
        if self.plane:
            n0, n1, n2 = self.n
        return 0.0, n0, n1, n2, ex, ey, ez, True


@dataclass(slots=True)
class Contact:
    """One active contact (scalar floats; base coordinates).

    Attributes
    ----------
    surface : int
        Index of the surface in the scene.
    normal_force : float
        Fn [N] (>= 0).
    normal : tuple of 3 floats
        Outward unit normal at the contact.
    point : tuple of 3 floats
        Closest point of the true (undeformed) surface to the ball centre [m].
    friction : tuple of 3 floats
        Friction force on the ball [N].
    force : tuple of 3 floats
        Total contact force on the ball, ``Fn n + friction`` [N].
    lever : tuple of 3 floats
        Where the force acts on the ball: ``tip - r n`` [m].
    """

    surface: int
    normal_force: float
    normal: tuple[float, float, float]
    point: tuple[float, float, float]
    friction: tuple[float, float, float]
    force: tuple[float, float, float]
    lever: tuple[float, float, float]


class ContactModel:
    """The pen and the scene, compiled for fast scalar evaluation.

    Parameters
    ----------
    scene : Scene
    tool : Tool
        Free length, spring constant and tip radius.
    params : PhysicsParams, optional

    Examples
    --------
    The pen pointing straight at a wall 229 mm from the sensor (ball radius
    1 mm, free length 230 mm) is pushed back 2 mm: 0.35 N/mm times 2 mm,
    minus the little the wall itself gives.

    >>> from surfid.fit.primitives import Plane
    >>> from surfid.robot import load_robot
    >>> from surfid.sim.scene import Scene, SceneSurface
    >>> wall = SceneSurface(name="wall", primitive=Plane(normal=[0, 0, -1], offset=-0.229))
    >>> model = ContactModel(Scene(name="w", surfaces=(wall,)), load_robot("irb2000").tool)
    >>> c, contacts = model.solve((0, 0, 0), (0, 0, 1), (0, 0, 0), 0.0)
    >>> round(c * 1000, 4), round(contacts[0].normal_force, 4)
    (1.9993, 0.6998)
    """

    def __init__(self, scene: Scene, tool: Tool, params: PhysicsParams | None = None) -> None:
        self.scene = scene
        self.params = params or PhysicsParams()
        self.kernels = tuple(_Kernel(i, s) for i, s in enumerate(scene.surfaces))
        self.length = tool.free_length
        self.radius = tool.tip_radius
        self.k_spring = tool.spring_constant
        self.c_max = max(tool.free_length - tool.tip_radius, 1e-6)

    def _spring(self, c: float) -> tuple[float, float]:
        p = self.params
        if c > p.stroke:
            return self.k_spring * c + p.stop_stiffness * (c - p.stroke), \
                self.k_spring + p.stop_stiffness
        return self.k_spring * c, self.k_spring

    def _evaluate(self, cands, c, p0, z, v):
        """Contacts at compression c; returns (g, dg/dc, contacts)."""
        r = self.radius
        zx, zy, zz = z
        tx, ty, tz = p0[0] - c * zx, p0[1] - c * zy, p0[2] - c * zz
        raw = []
        for ker in cands:
            hit = ker.closest(tx, ty, tz)
            if hit[0] < r:
                raw.append((ker, hit))
        if len(raw) > 1:
            raw = _prune(raw, r)
        vx, vy, vz = v
        eps2 = self.params.slip_velocity ** 2
        axial = 0.0
        slope = 0.0
        out: list[Contact] = []
        for ker, (d, nx, ny, nz, qx, qy, qz, _) in raw:
            fn = ker.k * (r - d)
            a = -(nx * zx + ny * zy + nz * zz)
            vn = vx * nx + vy * ny + vz * nz
            if a > 0.1:
                g = vn / a
                sx, sy, sz = vx + g * zx, vy + g * zy, vz + g * zz
            else:
                sx, sy, sz = vx - vn * nx, vy - vn * ny, vz - vn * nz
            norm = math.sqrt(sx * sx + sy * sy + sz * sz + eps2)
            mu_fn = ker.mu * fn / norm
            ffx, ffy, ffz = -mu_fn * sx, -mu_fn * sy, -mu_fn * sz
            fx, fy, fz = fn * nx + ffx, fn * ny + ffy, fn * nz + ffz
            f_axial = -(fx * zx + fy * zy + fz * zz)
            axial += f_axial
            # d(axial)/dc = k a b with b = axial force per newton of Fn
            slope += ker.k * a * (f_axial / fn)
            out.append(Contact(
                surface=ker.index, normal_force=fn, normal=(nx, ny, nz), point=(qx, qy, qz),
                friction=(ffx, ffy, ffz), force=(fx, fy, fz),
                lever=(tx - r * nx, ty - r * ny, tz - r * nz)))
        spring, dspring = self._spring(c)
        return spring - axial, dspring + slope, out

    def solve(self, o, z, v, c_prev: float):
        """Compression and contacts for one pose of the sensor.

        Parameters
        ----------
        o : 3 floats
            Origin of S in base [m].
        z : 3 floats
            z_S in base (unit).
        v : 3 floats
            Velocity [m/s] of the pen-fixed point at the ball centre (at the
            previous compression), for the friction direction.
        c_prev : float
            Previous compression [m] (start of the iteration).

        Returns
        -------
        c : float
            Spring compression [m].
        contacts : list of Contact
            Empty in free air.
        """
        ln, r = self.length, self.radius
        p0 = (o[0] + ln * z[0], o[1] + ln * z[1], o[2] + ln * z[2])
        # candidates: surfaces the ball may touch anywhere between the outer
        # stop, the previous compression and the end of the stroke (the
        # unbounded distance is linear along the pen for planes, convex for
        # cylinders and spheres)
        cands = []
        c1, c2 = c_prev, self.params.stroke
        reach = r + max(c1, c2)
        for ker in self.kernels:
            d0 = ker.near(*p0)
            if d0 >= reach:  # distance is 1-Lipschitz along the pen: out of reach
                continue
            if (d0 < r
                    or ker.near(p0[0] - c1 * z[0], p0[1] - c1 * z[1], p0[2] - c1 * z[2]) < r
                    or ker.near(p0[0] - c2 * z[0], p0[1] - c2 * z[1], p0[2] - c2 * z[2]) < r):
                cands.append(ker)
        if not cands:
            return 0.0, []
        lo, hi = 0.0, self.c_max
        c = min(max(c_prev, 0.0), hi)
        g, dg, contacts = self._evaluate(cands, c, p0, z, v)
        if c == 0.0 and g >= 0.0:
            return 0.0, contacts
        for _ in range(60):
            if abs(g) < 1e-7:
                return c, contacts
            if g > 0.0:
                hi = c
            else:
                lo = c
            c_new = c - g / dg if dg > 0.0 else 0.5 * (lo + hi)
            if c_new <= 0.0 and lo == 0.0:
                g0, _dg0, con0 = self._evaluate(cands, 0.0, p0, z, v)
                if g0 >= 0.0:
                    return 0.0, con0
                c_new = 0.5 * (lo + hi)
            if not (lo < c_new < hi):
                c_new = 0.5 * (lo + hi)
            if abs(c_new - c) < 1e-13:
                c = c_new
                g, dg, contacts = self._evaluate(cands, c, p0, z, v)
                return c, contacts
            c = c_new
            g, dg, contacts = self._evaluate(cands, c, p0, z, v)
        return c, contacts


def _prune(raw, r: float):
    """Drop duplicate edge contacts.

    Two bounded surfaces sharing an edge both report the edge point when the
    ball is over the edge: keep the deeper one. An edge point within the ball
    radius of another surface's interior contact is that surface's rim seen
    from its neighbour (the ball is over the neighbour, near the edge): drop it.
    """
    keep = []
    for i, (ker, hit) in enumerate(raw):
        if hit[7]:
            drop = False
            for j, (_, other) in enumerate(raw):
                if j == i:
                    continue
                dq = math.dist(hit[4:7], other[4:7])
                if not other[7] and dq < r:
                    drop = True
                    break
                deeper = other[0] < hit[0] or (other[0] == hit[0] and j < i)
                if other[7] and dq < 1e-9 and deeper:
                    drop = True
                    break
            if drop:
                continue
        keep.append((ker, hit))
    return keep


def resultant(contacts, o):
    """Total force [N] and moment about ``o`` [N·m] of the contacts, base axes."""
    fx = fy = fz = mx = my = mz = 0.0
    for con in contacts:
        f = con.force
        lx, ly, lz = con.lever[0] - o[0], con.lever[1] - o[1], con.lever[2] - o[2]
        fx += f[0]
        fy += f[1]
        fz += f[2]
        mx += ly * f[2] - lz * f[1]
        my += lz * f[0] - lx * f[2]
        mz += lx * f[1] - ly * f[0]
    return (fx, fy, fz), (mx, my, mz)


__all__ = ["Contact", "ContactModel", "PhysicsParams", "resultant"]
