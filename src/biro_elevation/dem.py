"""Digital elevation model access: SRTM `.hgt` (plain or zipped) and GeoTIFF tiles from one folder.

Why our own reader: the two formats are simple (a raw big-endian int16 grid; a TIFF with two geo
tags), and we need exact control over voids, tile borders, bad files and memory, which a GIS
stack would hide behind a heavy dependency. Heights are metres above the tiles' vertical datum
(SRTM: EGM96 geoid), interpolated bilinearly between grid posts.
"""

from __future__ import annotations

import math
import re
import zipfile
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biro_core.errors import BiroInputError

HGT_VOID = -32768
# SRTM sizes: 3 arc-second (1201 posts) and 1 arc-second (3601 posts) per 1 degree side.
HGT_SIZES = {2 * 1201 * 1201: 1201, 2 * 3601 * 3601: 3601}
# Heights outside this band are not terrain anywhere on Earth: treated as voids (garbled posts).
PLAUSIBLE_M = (-500.0, 9000.0)

# Reason codes returned per point by DemSource.lookup_detailed.
OK, NO_TILE, VOID, BAD_TILE = 0, 1, 2, 3
REASONS = {
    OK: "ok",
    NO_TILE: "no tile covers the point",
    VOID: "void in the tile",
    BAD_TILE: "tile unreadable",
}

_HGT_NAME = re.compile(r"([NS])(\d{2})([EW])(\d{3})", re.IGNORECASE)


class DemTileError(BiroInputError):
    """A tile file that cannot be used (corrupt, truncated, wrong size, unsupported geo tags)."""


@dataclass
class Tile:
    """One grid of posts. Row 0 is the northern edge; (lat_top, lon_left) is post (0, 0)."""

    name: str
    data: np.ndarray  # float32 metres, NaN = void that could not be filled
    lat_top: float
    lon_left: float
    dlat: float  # degrees between rows (positive, rows run south)
    dlon: float  # degrees between columns (positive, columns run east)
    voids: int = 0  # void posts in the file
    filled: int = 0  # of which filled from valid neighbours
    garbled: int = 0  # implausible posts treated as voids

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def bilinear(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """Bilinear height at points inside the post hull; NaN where a corner post is void."""
        nr, nc = self.data.shape
        r = (self.lat_top - lat) / self.dlat
        c = (lon - self.lon_left) / self.dlon
        r0 = np.clip(np.floor(r).astype(np.int64), 0, nr - 2)
        c0 = np.clip(np.floor(c).astype(np.int64), 0, nc - 2)
        fr = r - r0
        fc = c - c0
        d = self.data
        a = d[r0, c0]
        b = d[r0, c0 + 1]
        e = d[r0 + 1, c0]
        f = d[r0 + 1, c0 + 1]
        return (1 - fr) * ((1 - fc) * a + fc * b) + fr * ((1 - fc) * e + fc * f)


@dataclass
class _Entry:
    """A tile known from the folder scan; its grid is read only when a lookup needs it."""

    path: Path
    kind: str  # "hgt" or "tif"
    south: float  # hull of the posts (degrees)
    north: float
    west: float
    east: float
    spacing: float  # degrees between posts (finer tiles are preferred where tiles overlap)
    half_lat: float = 0.0  # half a pixel beyond the hull that the tile still covers (area pixels)
    half_lon: float = 0.0
    error: str | None = None


def fill_voids(data: np.ndarray, max_radius: int = 16) -> int:
    """Fill NaN posts in place with the mean of their valid 4-neighbours, growing inwards.

    Small voids (up to ~2*max_radius posts across) vanish; larger ones stay NaN so that lookups
    there report missing data instead of inventing terrain. Returns how many posts were filled.
    """
    void = np.isnan(data)
    n0 = int(void.sum())
    if n0 == 0:
        return 0
    for _ in range(max_radius):
        if not void.any():
            break
        vals = np.where(void, 0.0, data)
        ok = (~void).astype(np.float32)
        s = np.zeros_like(vals)
        k = np.zeros_like(ok)
        s[1:, :] += vals[:-1, :]
        k[1:, :] += ok[:-1, :]
        s[:-1, :] += vals[1:, :]
        k[:-1, :] += ok[1:, :]
        s[:, 1:] += vals[:, :-1]
        k[:, 1:] += ok[:, :-1]
        s[:, :-1] += vals[:, 1:]
        k[:, :-1] += ok[:, 1:]
        grow = void & (k > 0)
        if not grow.any():
            break
        data[grow] = s[grow] / k[grow]
        void &= ~grow
    return n0 - int(void.sum())


def _hgt_origin(name: str) -> tuple[int, int] | None:
    m = _HGT_NAME.search(name)
    if not m:
        return None
    lat = int(m.group(2)) * (1 if m.group(1).upper() == "N" else -1)
    lon = int(m.group(4)) * (1 if m.group(3).upper() == "E" else -1)
    return lat, lon


def _hgt_bytes(path: Path) -> bytes:
    """The raw grid of a plain or zipped .hgt file; DemTileError naming the file if unusable."""
    try:
        if path.suffix.lower() == ".zip":
            with zipfile.ZipFile(path) as zf:
                members = [i for i in zf.infolist() if i.filename.lower().endswith(".hgt")]
                if not members:
                    raise DemTileError(f"{path}: zip holds no .hgt file")
                return zf.read(members[0])
        return path.read_bytes()
    except DemTileError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        raise DemTileError(f"{path}: corrupt or truncated tile ({exc})") from exc


def _hgt_size(path: Path) -> int:
    """Uncompressed byte size without reading the grid (for the folder index)."""
    if path.suffix.lower() == ".zip":
        try:
            with zipfile.ZipFile(path) as zf:
                for i in zf.infolist():
                    if i.filename.lower().endswith(".hgt"):
                        return i.file_size
        except (zipfile.BadZipFile, OSError):
            return -1
        return -1
    return path.stat().st_size


def read_hgt(path: str | Path, fill_radius: int = 16) -> Tile:
    """Read an SRTM tile (1201² or 3601² big-endian int16 posts, void −32768), voids filled."""
    path = Path(path)
    origin = _hgt_origin(path.name)
    if origin is None:
        raise DemTileError(f"{path}: name does not say the tile's corner (expected e.g. N49E011.hgt)")
    raw = _hgt_bytes(path)
    n = HGT_SIZES.get(len(raw))
    if n is None:
        raise DemTileError(
            f"{path}: {len(raw)} bytes, expected {2 * 1201 * 1201} (3-arc-second) or "
            f"{2 * 3601 * 3601} (1-arc-second) — wrong size or truncated"
        )
    grid = np.frombuffer(raw, dtype=">i2").reshape(n, n)
    data = grid.astype(np.float32)
    voids = grid == HGT_VOID
    garbled = ~voids & ((data < PLAUSIBLE_M[0]) | (data > PLAUSIBLE_M[1]))
    data[voids | garbled] = np.nan
    nvoid = int(voids.sum() + garbled.sum())
    filled = fill_voids(data, fill_radius)
    lat0, lon0 = origin
    step = 1.0 / (n - 1)
    return Tile(path.name, data, lat0 + 1.0, float(lon0), step, step, nvoid, filled, int(garbled.sum()))


def _geokeys(tags) -> dict[int, int]:
    t = tags.get("GeoKeyDirectoryTag") or tags.get(34735)
    if t is None:
        return {}
    v = list(t.value)
    keys = {}
    for i in range(v[3]):
        kid, loc, _count, val = v[4 + 4 * i : 8 + 4 * i]
        if loc == 0:
            keys[int(kid)] = int(val)
    return keys


def _tif_geometry(path: Path) -> tuple[float, float, float, float, int, int, bool, float | None]:
    """(lat_top, lon_left, dlat, dlon, rows, cols, pixel_is_area, nodata) of a geographic GeoTIFF."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            tags = page.tags
            scale = tags.get("ModelPixelScaleTag") or tags.get(33550)
            tie = tags.get("ModelTiepointTag") or tags.get(33922)
            if scale is None or tie is None:
                raise DemTileError(f"{path}: GeoTIFF without ModelPixelScale/ModelTiepoint tags")
            sx, sy = float(scale.value[0]), float(scale.value[1])
            ti, tj, _tk, x, y = (float(v) for v in tie.value[:5])
            keys = _geokeys(tags)
            nod = tags.get("GDAL_NODATA") or tags.get(42113)
            nodata = None
            if nod is not None:
                try:
                    nodata = float(str(nod.value).strip().strip("\x00"))
                except ValueError:
                    nodata = None
            rows, cols = page.shape[0], page.shape[1]
    except DemTileError:
        raise
    except Exception as exc:  # tifffile raises many kinds on broken files
        raise DemTileError(f"{path}: unreadable GeoTIFF ({exc})") from exc
    if keys.get(1024, 2) != 2:  # GTModelTypeGeoKey: 2 = geographic lat/lon
        raise DemTileError(f"{path}: projected GeoTIFF (GTModelType {keys.get(1024)}); need lat/lon degrees")
    if sx <= 0 or sy <= 0:
        raise DemTileError(f"{path}: non-positive pixel scale {sx}, {sy}")
    area = keys.get(1025, 1) == 1  # GTRasterTypeGeoKey: 1 PixelIsArea (default), 2 PixelIsPoint
    half = 0.5 if area else 0.0
    lon_left = x - ti * sx + half * sx
    lat_top = y + tj * sy - half * sy
    return lat_top, lon_left, sy, sx, rows, cols, area, nodata


def read_geotiff(path: str | Path, fill_radius: int = 16) -> Tile:
    """Read a single-band geographic GeoTIFF of heights; nodata and −32768 become voids, filled."""
    import tifffile

    path = Path(path)
    lat_top, lon_left, dlat, dlon, rows, cols, _area, nodata = _tif_geometry(path)
    try:
        arr = tifffile.imread(path)
    except Exception as exc:
        raise DemTileError(f"{path}: unreadable GeoTIFF data ({exc})") from exc
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 2:
        raise DemTileError(f"{path}: expected one band of at least 2x2 pixels, got shape {arr.shape}")
    data = arr.astype(np.float32)
    voids = ~np.isfinite(data)
    if nodata is not None:
        voids |= data == np.float32(nodata)
    if np.issubdtype(arr.dtype, np.integer):
        voids |= arr == HGT_VOID
    garbled = ~voids & ((data < PLAUSIBLE_M[0]) | (data > PLAUSIBLE_M[1]))
    data[voids | garbled] = np.nan
    nvoid = int(voids.sum() + garbled.sum())
    filled = fill_voids(data, fill_radius)
    return Tile(path.name, data, lat_top, lon_left, dlat, dlon, nvoid, filled, int(garbled.sum()))


class DemSource:
    """All tiles in one folder, looked up by lat/lon with a memory-bounded LRU tile cache.

    Tiles are indexed by name or geo tags at construction; grids are read on first use. A tile
    that turns out unreadable is reported in `issues` and treated as absent (its points come
    back NaN with reason BAD_TILE) — one bad file never hides the good ones.
    """

    def __init__(self, folder: str | Path, max_cache_bytes: int = 256 * 2**20, fill_radius: int = 16):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise BiroInputError(f"DEM folder {self.folder} does not exist")
        self.max_cache_bytes = int(max_cache_bytes)
        self.fill_radius = int(fill_radius)
        self.issues: list[str] = []
        self._cache: OrderedDict[Path, Tile] = OrderedDict()
        self.loads = 0  # tile reads so far (cache misses), for tests and benchmarks
        self.entries = self._scan()
        # 1°x1° cell -> entries touching it (a country's worth of tiles stays cheap to search)
        self._cells: dict[tuple[int, int], list[int]] = {}
        for k, e in enumerate(self.entries):
            eps = 1e-9
            for i in range(math.floor(e.south - e.half_lat - eps), math.floor(e.north + e.half_lat + eps) + 1):
                for j in range(math.floor(e.west - e.half_lon - eps), math.floor(e.east + e.half_lon + eps) + 1):
                    self._cells.setdefault((i, j), []).append(k)

    # ----------------------------------------------------------------------------- folder scan
    def _scan(self) -> list[_Entry]:
        entries: list[_Entry] = []
        for p in sorted(self.folder.iterdir()):
            low = p.name.lower()
            if not p.is_file():
                continue
            if low.endswith(".hgt") or low.endswith(".hgt.zip") or (low.endswith(".zip") and _hgt_origin(low)):
                origin = _hgt_origin(p.name)
                if origin is None:
                    self.issues.append(f"{p}: .hgt name without tile corner, ignored")
                    continue
                n = HGT_SIZES.get(_hgt_size(p), 1201)
                lat0, lon0 = origin
                entries.append(_Entry(p, "hgt", lat0, lat0 + 1.0, lon0, lon0 + 1.0, 1.0 / (n - 1)))
            elif low.endswith(".tif") or low.endswith(".tiff"):
                try:
                    lat_top, lon_left, dlat, dlon, rows, cols, area, _nd = _tif_geometry(p)
                except DemTileError as exc:
                    self.issues.append(str(exc))
                    continue
                south = lat_top - (rows - 1) * dlat
                east = lon_left + (cols - 1) * dlon
                hl, hn = (dlat / 2, dlon / 2) if area else (0.0, 0.0)
                entries.append(_Entry(p, "tif", south, lat_top, lon_left, east, min(dlat, dlon), hl, hn))
        entries.sort(key=lambda e: e.spacing)  # finest first
        return entries

    # ----------------------------------------------------------------------------- tile cache
    def _load(self, entry: _Entry) -> Tile:
        tile = self._cache.get(entry.path)
        if tile is not None:
            self._cache.move_to_end(entry.path)
            return tile
        if entry.error:
            raise DemTileError(entry.error)
        try:
            tile = (read_hgt if entry.kind == "hgt" else read_geotiff)(entry.path, self.fill_radius)
        except DemTileError as exc:
            entry.error = str(exc)
            self.issues.append(str(exc))
            raise
        self.loads += 1
        if tile.voids:
            left = tile.voids - tile.filled
            self.issues.append(
                f"{entry.path.name}: {tile.voids} void posts ({tile.garbled} implausible), "
                f"{tile.filled} filled from neighbours, {left} left missing"
            )
        self._cache[entry.path] = tile
        while len(self._cache) > 1 and sum(t.nbytes for t in self._cache.values()) > self.max_cache_bytes:
            self._cache.popitem(last=False)
        return tile

    @property
    def cached_bytes(self) -> int:
        return sum(t.nbytes for t in self._cache.values())

    # ----------------------------------------------------------------------------- lookups
    def lookup_detailed(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """Heights (m, NaN where unknown) and a reason code per point (OK, NO_TILE, VOID, BAD_TILE)."""
        lat = np.atleast_1d(np.asarray(lat, dtype=float))
        lon = np.atleast_1d(np.asarray(lon, dtype=float))
        lat, lon = np.broadcast_arrays(lat, lon)
        h = np.full(lat.shape, np.nan)
        reason = np.full(lat.shape, NO_TILE, dtype=np.int8)
        finite = np.isfinite(lat) & np.isfinite(lon)
        open_ = finite.copy()
        for e in self._candidates(lat[finite], lon[finite]):
            m = open_ & (lat >= e.south) & (lat <= e.north) & (lon >= e.west) & (lon <= e.east)
            if not m.any():
                continue
            try:
                tile = self._load(e)
            except DemTileError:
                reason[m & (reason == NO_TILE)] = BAD_TILE
                continue
            v = tile.bilinear(lat[m], lon[m])
            idx = np.flatnonzero(m)
            good = np.isfinite(v)
            h[idx[good]] = v[good]
            reason[idx[good]] = OK
            reason[idx[~good]] = VOID
            open_[idx[good]] = False
        # Half a pixel beyond an area-registered GeoTIFF's post hull: the corners lie in the
        # neighbouring tile, so interpolate between the two tiles' posts.
        rest = np.flatnonzero(open_ & (reason == NO_TILE))
        if rest.size:
            self._border(lat, lon, rest, h, reason)
        return h, reason

    def _candidates(self, lat: np.ndarray, lon: np.ndarray) -> list[_Entry]:
        """Entries that may hold any of the points, finest first."""
        if lat.size == 0:
            return []
        if len(self.entries) <= 4:
            return self.entries  # nothing to gain from the cell index
        code = np.unique((np.floor(lat).astype(np.int64) + 90) * 400 + (np.floor(lon).astype(np.int64) + 180))
        ks: set[int] = set()
        for c in code.tolist():
            ks.update(self._cells.get((c // 400 - 90, c % 400 - 180), ()))
        return [self.entries[k] for k in sorted(ks)]

    def _border(self, lat, lon, idx, h, reason) -> None:
        for e in self.entries:
            if not (e.half_lat or e.half_lon) or e.error:
                continue
            la, lo = lat[idx], lon[idx]
            m = (
                (la >= e.south - e.half_lat)
                & (la <= e.north + e.half_lat)
                & (lo >= e.west - e.half_lon)
                & (lo <= e.east + e.half_lon)
                & (reason[idx] == NO_TILE)
            )
            if not m.any():
                continue
            tile = self._load(e)
            for i in idx[m]:
                r = (tile.lat_top - lat[i]) / tile.dlat
                c = (lon[i] - tile.lon_left) / tile.dlon
                r0, c0 = math.floor(r), math.floor(c)
                fr, fc = r - r0, c - c0
                clat = np.array([r0, r0, r0 + 1, r0 + 1], float)
                clon = np.array([c0, c0 + 1, c0, c0 + 1], float)
                cl = tile.lat_top - clat * tile.dlat
                co = tile.lon_left + clon * tile.dlon
                # Inner corners come from this tile, outer ones from whichever tile holds them.
                eps = 1e-9
                inside = (cl >= e.south - eps) & (cl <= e.north + eps) & (co >= e.west - eps) & (co <= e.east + eps)
                vals = np.full(4, np.nan)
                if inside.any():
                    vals[inside] = tile.bilinear(cl[inside], co[inside])
                out = ~inside
                for k in np.flatnonzero(out):
                    others = [o for o in self.entries if o is not e and not o.error]
                    for o in others:
                        if o.south - eps <= cl[k] <= o.north + eps and o.west - eps <= co[k] <= o.east + eps:
                            try:
                                vals[k] = self._load(o).bilinear(cl[k : k + 1], co[k : k + 1])[0]
                            except DemTileError:
                                pass
                            break
                w = np.array([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc), fr * fc])
                if np.all(np.isfinite(vals)):
                    h[i] = float(w @ vals)
                    reason[i] = OK

    def lookup(self, lat, lon) -> np.ndarray:
        """Vectorized heights (m); NaN where no tile, an unfilled void or an unreadable tile."""
        return self.lookup_detailed(lat, lon)[0]

    def height(self, lat: float, lon: float) -> float:
        """One height, or BiroInputError saying why there is none (for the CLI and strict callers)."""
        h, r = self.lookup_detailed(lat, lon)
        if r[0] == OK:
            return float(h[0])
        if r[0] == BAD_TILE:
            bad = [e.error for e in self.entries if e.error]
            raise DemTileError(bad[-1] if bad else f"tile for ({lat}, {lon}) unreadable")
        if r[0] == VOID:
            raise BiroInputError(f"({lat}, {lon}): void in the DEM tile, no valid posts near enough to fill")
        raise BiroInputError(f"({lat}, {lon}) lies outside every tile in {self.folder} ({len(self.entries)} tiles)")

    def __repr__(self) -> str:
        return f"DemSource({str(self.folder)!r}, {len(self.entries)} tiles)"


def tile_name(lat: float, lon: float) -> str:
    """SRTM tile name holding a point, e.g. N49E011 — for messages that say which tile is missing."""
    la, lo = math.floor(lat), math.floor(lon)
    return f"{'N' if la >= 0 else 'S'}{abs(la):02d}{'E' if lo >= 0 else 'W'}{abs(lo):03d}"
