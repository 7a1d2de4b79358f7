"""A typed, blocking client for the ``cairn.v1.Planner`` service.

::

    with cairn.Client("127.0.0.1:50051", timeout=30) as client:
        site = client.create_site("yard", heights, cell=0.01, start=(0.2, 0.32), target=[[...]])
        gap = client.get_mars_gap(site.id)

Every method sends one RPC (``update_structure`` and ``report_placement``
with a bare array send a GetSite first, for the grid) and returns the
response message (see :mod:`cairn.pb`). Failures raise the typed exceptions
of :mod:`cairn.errors`. Arguments take numpy arrays and tuples where the
API has geometry, or the messages themselves.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, TypeVar, Union

import grpc
import numpy as np

from cairn import convert, errors, pb

T = TypeVar("T")

#: Largest message the client sends or accepts by default, bytes: above the
#: server's default limit (32 MiB) so that the server's limit is the one
#: that applies, and far above grpc's 4 MiB receive default, which a
#: 1024 x 1024 height map (8 MiB) would exceed.
DEFAULT_MAX_MESSAGE_BYTES = 64 * 1024 * 1024

#: The address a server started with no flags listens on.
DEFAULT_ADDRESS = "127.0.0.1:50051"

Terrain = Union[pb.HeightMap, np.ndarray, Sequence[Sequence[float]]]
PoseLike = Union[pb.Pose, np.ndarray, Sequence[Sequence[float]]]
ParamsLike = Union[pb.Parameters, Mapping[str, Any], None]


def _one_address(address: str) -> tuple[str, bool]:
    for scheme, tls in (("http://", False), ("grpc://", False), ("https://", True)):
        if address.startswith(scheme):
            return address[len(scheme) :].rstrip("/"), tls
    if "://" in address:
        raise ValueError(f"address {address!r}: use host:port, http://host:port, or https://host:port for TLS")
    return address, False


def _address(address: str) -> tuple[str, bool]:
    """The gRPC target and whether the address asks for TLS (``https://``).
    Several comma-separated ``IP:port`` addresses become one ``ipv4:`` (or
    ``ipv6:``) target, balanced round robin."""
    parts = [_one_address(a.strip()) for a in address.split(",") if a.strip()]
    if not parts:
        raise ValueError("address: give host:port")
    if len(parts) == 1:
        return parts[0]
    if len({tls for _, tls in parts}) != 1:
        raise ValueError(f"address {address!r}: every replica must be http:// or every one https://")
    hosts = [h for h, _ in parts]
    for family, prefix in ((socket.AF_INET, "ipv4:"), (socket.AF_INET6, "ipv6:")):
        try:
            for h in hosts:
                socket.inet_pton(family, h.rsplit(":", 1)[0].strip("[]"))
        except OSError:
            continue
        return prefix + ",".join(hosts), parts[0][1]
    raise ValueError(f"address {address!r}: several replicas must be IP:port (or give one DNS name with several addresses)")


#: The channel's service config: round robin over every address of the
#: target (several replicas, or a DNS name with several addresses), each
#: taken out of the rotation while its health check says NOT_SERVING.
_SERVICE_CONFIG = json.dumps(
    {"loadBalancingConfig": [{"round_robin": {}}], "healthCheckConfig": {"serviceName": "cairn.v1.Planner"}}
)


def _read(path: str | os.PathLike[str] | None, what: str) -> bytes | None:
    if path is None:
        return None
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise ValueError(f"{what} {os.fspath(path)!r}: {e.strerror}") from None


def _pose(value: PoseLike) -> pb.Pose:
    return value if isinstance(value, pb.Pose) else convert.pose_from_matrix(value)


def _params(value: ParamsLike) -> pb.Parameters | None:
    return None if value is None else convert.parameters(value)


class Client:
    """A connection to a Cairn server.

    ``address`` is ``host:port`` (``http://host:port`` is accepted too),
    several comma-separated ``IP:port`` replicas (balanced round robin
    over those whose health is SERVING; a DNS name with several addresses
    is balanced the same way), or ``https://host:port`` for a server with
    TLS: then ``ca_file`` is
    the CA certificate (PEM) to trust (default: the system's roots), and
    ``client_cert`` and ``client_key`` (PEM files) are this client's
    certificate for a server with mutual TLS. ``token`` is the bearer
    token for a server with ``--auth-tokens``, sent as ``authorization:
    Bearer TOKEN`` on every call; ``None`` means ``$CAIRN_TOKEN`` if set,
    and ``""`` none.

    ``timeout`` is the default deadline of every call in seconds (``None``
    for none), which each method's ``timeout`` argument overrides;
    ``wait_for_ready`` makes calls wait for the server to come up instead of
    failing at once with :class:`~cairn.errors.Unavailable`. Pass a ready
    ``channel`` to use your own (interceptors, other credentials); the
    client then does not close it. ``client_id`` names this client to the
    server's fair queue (the ``x-cairn-client`` metadata key): give each
    robot its own, so that one robot's burst of plans cannot starve
    another's. On a server with tokens the token's name is the identity
    instead.
    """

    def __init__(
        self,
        address: str = DEFAULT_ADDRESS,
        *,
        timeout: float | None = 60.0,
        wait_for_ready: bool = False,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        channel: grpc.Channel | None = None,
        client_id: str | None = None,
        token: str | None = None,
        ca_file: str | os.PathLike[str] | None = None,
        client_cert: str | os.PathLike[str] | None = None,
        client_key: str | os.PathLike[str] | None = None,
    ) -> None:
        self.address, self.tls = _address(address)
        if token is None:
            token = os.environ.get("CAIRN_TOKEN", "")
        token = token.strip()
        if token and not (token.isascii() and token.isprintable()):
            raise ValueError("token: a token must be printable ASCII (it travels in a header)")
        metadata: list[tuple[str, str]] = []
        if client_id:
            metadata.append(("x-cairn-client", client_id))
        if token:
            metadata.append(("authorization", f"Bearer {token}"))
        self._metadata: tuple[tuple[str, str], ...] = tuple(metadata)
        self.timeout = timeout
        self.wait_for_ready = wait_for_ready
        self._owns_channel = channel is None
        if not self.tls and (ca_file or client_cert or client_key):
            raise ValueError(f"ca_file, client_cert and client_key are for TLS: use an https:// address, not {address!r}")
        if (client_cert is None) != (client_key is None):
            raise ValueError("client_cert and client_key go together")
        if channel is None:
            options = [
                ("grpc.max_send_message_length", max_message_bytes),
                ("grpc.max_receive_message_length", max_message_bytes),
                ("grpc.service_config", _SERVICE_CONFIG),
            ]
            if "," in self.address:
                # A list target has no authority of its own (the list is
                # not a valid :authority header): name the first replica.
                options.append(("grpc.default_authority", self.address.split(":", 1)[1].split(",")[0]))
            if self.tls:
                credentials = grpc.ssl_channel_credentials(
                    root_certificates=_read(ca_file, "ca_file"),
                    private_key=_read(client_key, "client_key"),
                    certificate_chain=_read(client_cert, "client_cert"),
                )
                channel = grpc.secure_channel(self.address, credentials, options=options)
            else:
                channel = grpc.insecure_channel(self.address, options=options)
        self._channel = channel
        #: The generated stub, for anything the wrapper does not cover.
        self.stub = pb.PlannerStub(channel)
        self._closed = False

    @classmethod
    def from_env(cls, **kwargs: Any) -> Client:
        """A client for the address in ``$CAIRN_SERVER`` (default
        ``127.0.0.1:50051``), with ``$CAIRN_TOKEN``, and for an https://
        address ``$CAIRN_TLS_CA``, ``$CAIRN_CLIENT_CERT`` and
        ``$CAIRN_CLIENT_KEY``, as the ``cairn`` CLI reads them. Keyword
        arguments win."""
        address = os.environ.get("CAIRN_SERVER", DEFAULT_ADDRESS)
        if _address(address)[1]:
            for key, var in (("ca_file", "CAIRN_TLS_CA"), ("client_cert", "CAIRN_CLIENT_CERT"), ("client_key", "CAIRN_CLIENT_KEY")):
                if os.environ.get(var):
                    kwargs.setdefault(key, os.environ[var])
        return cls(address, **kwargs)

    # --- lifetime ------------------------------------------------------

    def close(self) -> None:
        """Closes the channel (if the client made it). Idempotent."""
        if not self._closed and self._owns_channel:
            self._channel.close()
        self._closed = True

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        scheme = "https://" if self.tls else ""
        return f"Client({scheme + self.address!r}, timeout={self.timeout}, {state})"

    def wait_until_ready(self, timeout: float = 10.0) -> None:
        """Blocks until the channel connects; raises
        :class:`~cairn.errors.Unavailable` after ``timeout`` seconds."""
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise errors.Unavailable(f"no Cairn server answered at {self.address} within {timeout} s") from None

    def _call(self, method: str, request: Any, timeout: float | None) -> Any:
        if self._closed:
            raise RuntimeError("the client is closed")
        fn: Callable[..., Any] = getattr(self.stub, method)
        deadline = self.timeout if timeout is None else timeout
        try:
            return fn(request, timeout=deadline, wait_for_ready=self.wait_for_ready, metadata=self._metadata or None)
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e, method) from e

    def _pages(self, fetch: Callable[[str], Any], items: str) -> Iterator[Any]:
        token = ""
        while True:
            page = fetch(token)
            yield from getattr(page, items)
            token = page.next_page_token
            if not token:
                return

    def _height_map(self, site_id: str, terrain: Terrain, timeout: float | None) -> pb.HeightMap:
        """A height map on the site's grid: a message as it is, or an array
        placed on the grid the server reports for the site."""
        if isinstance(terrain, pb.HeightMap):
            return terrain
        site = self.get_site(site_id, timeout=timeout)
        return convert.height_map_from_array(terrain, site.cell, (site.origin_x, site.origin_y))

    # --- sites ---------------------------------------------------------

    def create_site(
        self,
        name: str,
        terrain: Terrain,
        *,
        start: pb.Pose2D | Sequence[float],
        target: pb.TargetArea | np.ndarray | Sequence[Sequence[float]],
        cell: float | None = None,
        origin: Sequence[float] = (0.0, 0.0),
        robot: pb.RobotModel | None = None,
        parameters: ParamsLike = None,
        timeout: float | None = None,
    ) -> pb.Site:
        """CreateSite. ``terrain`` is a HeightMap, or an array ``(ny, nx)``
        of heights (m) with ``cell`` (m) and ``origin`` (the centre of cell
        (0, 0)). ``start`` is ``(x, y[, yaw])``; ``target`` a TargetArea or
        polygon vertices ``(k, 2)``. ``robot`` unset means Cairn's default
        rover; ``parameters`` are the site's defaults."""
        if isinstance(terrain, pb.HeightMap):
            height_map = terrain
        else:
            if cell is None:
                raise ValueError("create_site: cell (m) is required when terrain is an array")
            height_map = convert.height_map_from_array(terrain, cell, origin)
        req = pb.CreateSiteRequest(
            name=name,
            height_map=height_map,
            start=convert.pose2d(start),
            target=target if isinstance(target, pb.TargetArea) else convert.polygon_target(target),
        )
        if robot is not None:
            req.robot.CopyFrom(robot)
        params = _params(parameters)
        if params is not None:
            req.parameters.CopyFrom(params)
        return self._call("CreateSite", req, timeout)

    def get_site(self, site_id: str, *, timeout: float | None = None) -> pb.Site:
        """GetSite."""
        return self._call("GetSite", pb.GetSiteRequest(site_id=site_id), timeout)

    def list_sites(self, *, page_size: int = 0, page_token: str = "", timeout: float | None = None) -> pb.ListSitesResponse:
        """ListSites: one page (``page_size`` 0 means the server's 100)."""
        return self._call("ListSites", pb.ListSitesRequest(page_size=page_size, page_token=page_token), timeout)

    def iter_sites(self, *, page_size: int = 0, timeout: float | None = None) -> Iterator[pb.Site]:
        """Every site, fetching page after page."""
        return self._pages(lambda t: self.list_sites(page_size=page_size, page_token=t, timeout=timeout), "sites")

    def delete_site(self, site_id: str, *, timeout: float | None = None) -> None:
        """DeleteSite: the site and everything recorded for it."""
        self._call("DeleteSite", pb.DeleteSiteRequest(site_id=site_id), timeout)

    # --- structure versions --------------------------------------------

    def update_structure(
        self,
        site_id: str,
        terrain: Terrain,
        *,
        cause: pb.StructureCause = pb.STRUCTURE_CAUSE_RESCAN,
        expected_version: int | None = None,
        timeout: float | None = None,
    ) -> pb.Structure:
        """UpdateStructure: a new version of the site's height map. An array
        ``(ny, nx)`` is placed on the site's grid. With
        ``expected_version``, the update applies only if the latest version
        is that one, else :class:`~cairn.errors.FailedPrecondition`."""
        req = pb.UpdateStructureRequest(site_id=site_id, height_map=self._height_map(site_id, terrain, timeout), cause=cause)
        if expected_version is not None:
            req.expected_version = expected_version
        return self._call("UpdateStructure", req, timeout)

    def get_structure(self, site_id: str, version: int | None = None, *, timeout: float | None = None) -> pb.Structure:
        """GetStructure: ``version`` unset means the latest."""
        req = pb.GetStructureRequest(site_id=site_id)
        if version is not None:
            req.version = version
        return self._call("GetStructure", req, timeout)

    # --- stones --------------------------------------------------------

    def register_stone(
        self,
        site_id: str,
        *,
        mesh: pb.Mesh | tuple[np.ndarray, np.ndarray] | None = None,
        mesh_file: pb.MeshFile | str | os.PathLike[str] | None = None,
        scan: pb.StoneScan | None = None,
        scale: float | None = None,
        name: str = "",
        density: float | None = None,
        seed: int = 0,
        mesh_samples: int | None = None,
        timeout: float | None = None,
    ) -> pb.Stone:
        """RegisterStone from exactly one of: ``mesh`` (a Mesh or
        ``(vertices, triangles)`` arrays, metres), ``mesh_file`` (a MeshFile
        or the path of an .obj/.ply file, with ``scale`` to metres) or
        ``scan`` (a StoneScan, see :func:`cairn.convert.stone_scan`).
        ``density`` kg/m^3 (server default 2300); ``seed`` seeds the mesh
        samples."""
        given = [k for k, v in (("mesh", mesh), ("mesh_file", mesh_file), ("scan", scan)) if v is not None]
        if len(given) != 1:
            raise ValueError(f"register_stone: give exactly one of mesh, mesh_file, scan (got {given or 'none'})")
        if scale is not None and mesh_file is None:
            raise ValueError("register_stone: scale applies to mesh_file only")
        req = pb.RegisterStoneRequest(site_id=site_id, name=name, seed=seed)
        if mesh is not None:
            req.mesh.CopyFrom(mesh if isinstance(mesh, pb.Mesh) else convert.mesh_from_arrays(*mesh))
        elif mesh_file is not None:
            if isinstance(mesh_file, pb.MeshFile):
                req.mesh_file.CopyFrom(mesh_file)
                if scale is not None:
                    req.mesh_file.scale = float(scale)
            else:
                req.mesh_file.CopyFrom(convert.mesh_file(mesh_file, scale))
        elif scan is not None:
            req.scan.CopyFrom(scan)
        if density is not None:
            req.density = float(density)
        if mesh_samples is not None:
            req.mesh_samples = mesh_samples
        return self._call("RegisterStone", req, timeout)

    def get_stone(self, stone_id: str, *, summary_only: bool = False, timeout: float | None = None) -> pb.Stone:
        """GetStone; ``summary_only`` leaves out the meshes."""
        return self._call("GetStone", pb.GetStoneRequest(stone_id=stone_id, summary_only=summary_only), timeout)

    def list_stones(
        self,
        site_id: str,
        *,
        unplaced_only: bool = False,
        include_meshes: bool = False,
        page_size: int = 0,
        page_token: str = "",
        timeout: float | None = None,
    ) -> pb.ListStonesResponse:
        """ListStones: one page."""
        req = pb.ListStonesRequest(
            site_id=site_id,
            page_size=page_size,
            page_token=page_token,
            unplaced_only=unplaced_only,
            include_meshes=include_meshes,
        )
        return self._call("ListStones", req, timeout)

    def iter_stones(
        self,
        site_id: str,
        *,
        unplaced_only: bool = False,
        include_meshes: bool = False,
        page_size: int = 0,
        timeout: float | None = None,
    ) -> Iterator[pb.Stone]:
        """Every stone of a site, page after page."""
        return self._pages(
            lambda t: self.list_stones(
                site_id,
                unplaced_only=unplaced_only,
                include_meshes=include_meshes,
                page_size=page_size,
                page_token=t,
                timeout=timeout,
            ),
            "stones",
        )

    # --- what to build ---------------------------------------------------

    def get_mars_gap(
        self,
        site_id: str,
        *,
        structure_version: int | None = None,
        overrides: ParamsLike = None,
        timeout: float | None = None,
    ) -> pb.MarsGap:
        """GetMarsGap: t*, the corridor, u and the gap ``u - h``
        (``structure_version`` unset means the latest; only the ``mars``
        overrides matter)."""
        req = pb.GetMarsGapRequest(site_id=site_id)
        if structure_version is not None:
            req.structure_version = structure_version
        params = _params(overrides)
        if params is not None:
            req.overrides.CopyFrom(params)
        return self._call("GetMarsGap", req, timeout)

    def check_navigability(
        self,
        site_id: str,
        *,
        structure_version: int | None = None,
        from_pose: pb.Pose2D | Sequence[float] | None = None,
        timeout: float | None = None,
    ) -> pb.Navigability:
        """CheckNavigability, from the site's start or from ``from_pose``
        ``(x, y[, yaw])``."""
        req = pb.CheckNavigabilityRequest(site_id=site_id)
        if structure_version is not None:
            req.structure_version = structure_version
        if from_pose is not None:
            # `from` is a Python keyword: set the field by name.
            getattr(req, "from").CopyFrom(convert.pose2d(from_pose))
        return self._call("CheckNavigability", req, timeout)

    # --- where to put a stone ------------------------------------------

    def plan_deposition(
        self,
        site_id: str,
        stone_ids: str | Sequence[str],
        *,
        overrides: ParamsLike = None,
        seed: int = 0,
        max_results: int = 0,
        expected_structure_version: int | None = None,
        robot_pose: pb.Pose2D | Sequence[float] | None = None,
        include_candidates: bool = False,
        timeout: float | None = None,
    ) -> pb.DepositionPlan:
        """PlanDeposition for the first of ``stone_ids`` that has a valid
        pose; ``max_results`` 0 means the server's 10. ``robot_pose``
        ``(x, y[, yaw])`` is where the robot is (default the site's start):
        every stand pose of the plan is one it can drive to from there.
        ``include_candidates`` returns every candidate of the search in
        ``plan.candidates`` (for :func:`cairn.viz.log_plan`)."""
        ids = [stone_ids] if isinstance(stone_ids, str) else list(stone_ids)
        req = pb.PlanDepositionRequest(
            site_id=site_id, stone_ids=ids, seed=seed, max_results=max_results, include_candidates=include_candidates
        )
        params = _params(overrides)
        if params is not None:
            req.overrides.CopyFrom(params)
        if expected_structure_version is not None:
            req.expected_structure_version = expected_structure_version
        if robot_pose is not None:
            req.robot_pose.CopyFrom(convert.pose2d(robot_pose))
        return self._call("PlanDeposition", req, timeout)

    def get_plan(self, plan_id: str, *, timeout: float | None = None) -> pb.DepositionPlan:
        """GetPlan."""
        return self._call("GetPlan", pb.GetPlanRequest(plan_id=plan_id), timeout)

    # --- what happened ---------------------------------------------------

    def report_placement(
        self,
        site_id: str,
        stone_id: str,
        *,
        outcome: pb.PlacementOutcome,
        intended: PoseLike,
        observed: PoseLike | None = None,
        structure: Terrain | None = None,
        plan_id: str = "",
        expected_structure_version: int | None = None,
        request_id: str = "",
        timeout: float | None = None,
    ) -> pb.PlacementReport:
        """ReportPlacement. ``outcome`` is a ``pb.PLACEMENT_OUTCOME_*``;
        poses are Pose messages or 4x4 matrices; ``structure`` (the rescan,
        a HeightMap or an array on the site's grid) becomes a new structure
        version; a retry with the same ``request_id`` returns the first
        report."""
        req = pb.ReportPlacementRequest(
            site_id=site_id,
            stone_id=stone_id,
            plan_id=plan_id,
            outcome=outcome,
            intended=_pose(intended),
            request_id=request_id,
        )
        if observed is not None:
            req.observed.CopyFrom(_pose(observed))
        if structure is not None:
            req.structure.CopyFrom(self._height_map(site_id, structure, timeout))
        if expected_structure_version is not None:
            req.expected_structure_version = expected_structure_version
        return self._call("ReportPlacement", req, timeout)

    def list_placements(
        self, site_id: str, *, page_size: int = 0, page_token: str = "", timeout: float | None = None
    ) -> pb.ListPlacementsResponse:
        """ListPlacements: one page, in sequence order."""
        req = pb.ListPlacementsRequest(site_id=site_id, page_size=page_size, page_token=page_token)
        return self._call("ListPlacements", req, timeout)

    def estimate_placement_noise(self, site_id: str, *, timeout: float | None = None) -> pb.PlacementNoiseEstimate:
        """EstimatePlacementNoise: the release error the site's placement reports show.

        The estimate's optional fields are unset until at least 3 reports
        have an observed pose; ``learned`` is the noise level 5 uses when the
        site's ``noise.learn_min_reports`` is set and reached.
        """
        return self._call("EstimatePlacementNoise", pb.EstimatePlacementNoiseRequest(site_id=site_id), timeout)

    def iter_placements(self, site_id: str, *, page_size: int = 0, timeout: float | None = None) -> Iterator[pb.PlacementReport]:
        """Every placement report of a site, page after page."""
        return self._pages(
            lambda t: self.list_placements(site_id, page_size=page_size, page_token=t, timeout=timeout), "placements"
        )


__all__ = ["Client", "DEFAULT_ADDRESS", "DEFAULT_MAX_MESSAGE_BYTES"]
