"""What the WebGL2 page draws from: the scene (``SceneData``: cameras relative to the rig
origin, lookups, per-frame colour and depth as the kernels read them, the settings
``Player.render`` would pick) and, for a single H.264 colour stream, the packets its
WebCodecs decoder takes (``BrowserVideo``). ``lfplay.viewer.webgl`` serves them.
"""

from __future__ import annotations

import json
import threading
import zlib

import numpy as np


def _f32(a) -> list:
    """float32 values as JSON numbers (each one exactly: a float32 widens to a double without loss)."""
    return [float(v) for v in np.asarray(a, np.float32).reshape(-1)]


def _vec(v) -> list:
    return [float(np.float32(x)) for x in v]


class SceneData:
    """What the page reads of one asset, taken from the Player's kernel state (module docstring)."""

    def __init__(self, player):
        from lfplay.playback.noise import cubic_weight
        from lfplay.playback.settings import DEFAULT_APERTURE, DEFAULT_EXPONENT, DEFAULT_ITERATIONS
        from lfplay.playback.state import search_for_iterations

        self.player = player
        a = player.asset
        self.kind = a.surface.kind
        self.lock = threading.RLock()
        st = player.state(0, need_depth=a.has_depth)
        self.state0 = st
        self.spacing = float(st.spacing)
        self.origin = np.asarray(st.origin, np.float64)
        s = {"focus_distance": float(player.focus_distance), "spacing": self.spacing,
             "aperture_radius": DEFAULT_APERTURE * self.spacing, "aperture_exponent": DEFAULT_EXPONENT,
             "has_depth": bool(a.has_depth), "depth_from_proxies": bool(a.proxies)}
        if a.has_depth and not a.proxies:
            near, far = a.depth_range
            sp = search_for_iterations(near, far, DEFAULT_ITERATIONS, "march")
            da = player.depth_aperture
            s.update(depth_aperture_radius=float(da["radius"]) * self.spacing,
                     depth_aperture_exponent=float(da["exponent"]),
                     search={"near": float(near), "far": float(far), "steps": int(sp.steps), "bisect": int(sp.bisect),
                             "cams": int(sp.cams), "tol": float(sp.tol), "cubic": cubic_weight(player.noise_sigma)})
        self.settings = s
        self._lookups: dict[float, dict] = {}
        self.video = BrowserVideo.of(a)

    def cameras(self) -> dict:
        st = self.state0
        rig = self._rig(self.settings["aperture_radius"])
        return {"pos": _f32(st.cam_pos.numpy()), "rot": _f32(st.cam_rot.numpy()), "k": _f32(st.cam_k.numpy()),
                "x": _f32(rig.cams.x.numpy())}

    def _rig(self, alpha: float):
        st = self.state0
        return st.rig if self.kind == "plane" else st.lookup(float(alpha))[1]

    def lookup(self, alpha: float) -> dict:
        """The rig's lookup struct for aperture ``alpha`` as the kernels get it (planar: one grid)."""
        key = 0.0 if self.kind == "plane" else float(alpha)
        with self.lock:
            if key in self._lookups:
                return self._lookups[key]
            rig = self._rig(alpha)
            out = {"cell_start": [int(v) for v in rig.cams.cell_start.numpy()],
                   "cell_items": [int(v) for v in rig.cams.cell_items.numpy()], "near": float(np.float32(rig.cams.near))}
            if self.kind == "plane":
                out.update(n=_vec(rig.n), u_axis=_vec(rig.u_axis), v_axis=_vec(rig.v_axis),
                           grid_origin=_vec(rig.grid_origin), cell=float(np.float32(rig.cell)), gnx=int(rig.gnx),
                           gny=int(rig.gny), view_ok=int(rig.view_ok), view_x=_vec(rig.view_x), view_y=_vec(rig.view_y),
                           view_ab=_vec(rig.view_ab), view_slope=_vec(rig.view_slope))
            else:
                out.update(radius=float(np.float32(rig.radius)), facing=float(rig.facing), grid=int(rig.grid),
                           reach=float(np.float32(rig.reach)), reach_a=float(np.float32(rig.reach_a)),
                           aperture_cells=int(rig.aperture_cells), k_cells=int(rig.k_cells), x_cells=int(rig.x_cells))
            if len(self._lookups) >= 8:
                self._lookups.pop(next(iter(self._lookups)))
            self._lookups[key] = out
            return out

    def scene_json(self) -> dict:
        """The page's scene: the rig kind, the origin (float64), cameras, tile size, frames,
        colour space, the loop's fade (``loop_blend`` frames), the browser-decodable colour
        video (``video``: ``BrowserVideo.info``, or null) and the settings ``Player.render``
        would use."""
        a = self.player.asset
        w, h = a.tile
        out = {"kind": self.kind, "origin": [float(v) for v in self.origin], "count": len(a.cameras),
               "tile": [int(w), int(h)], "frames": int(a.frames), "fps": float(a.fps), "color_space": a.color_space,
               "colour_dtype": "float32" if a.color_encoding == "exr" else "uint8",
               "up": [float(v) for v in a.up], "settings": self.settings, "cameras": self.cameras()}
        if self.kind == "sphere":
            out["facing"] = a.surface.facing
            out["radius"] = float(a.surface.radius)
        out["loop_blend"] = int(self.player.loop_blend)
        out["video"] = self.video.info() if self.video is not None else None
        dp = self.player.default_pose
        out["default_pose"] = {"position": [float(v) for v in dp.position],
                               "rotation": [float(v) for v in np.asarray(dp.rotation).reshape(-1)]}
        return out

    def frame_bytes(self, frame: int, what: str) -> bytes:
        a = self.player.asset
        if not 0 <= frame < a.frames:
            raise KeyError(frame)
        with self.lock:
            st = self.player.state(frame, need_depth=(what == "depth"))
            if what == "depth":
                if not st.has_depth:
                    raise KeyError(what)
                return np.ascontiguousarray(st.depth.numpy(), "<f4").tobytes()
            tiles = st.colour_tiles()
        if a.color_encoding == "exr":
            return np.ascontiguousarray(tiles, "<f4").tobytes()
        return np.clip(np.rint(np.asarray(tiles, np.float32) * 255.0), 0, 255).astype(np.uint8).tobytes()


class BrowserVideo:
    """The colour atlas video as the page's WebCodecs decoder takes it: one H.264 stream (the
    asset's ``frames/color.mkv``, not a grouped asset's per-group streams), its ``avcC``
    extradata as the decoder's description, and each GOP's packets as stored, in decode order.

    Frame i is the packet whose timestamp maps to display index i (``VideoReader``'s rule, the
    Player's frame numbering), so a packet carries its frame index and the page identifies
    each decoded frame by it. Every GOP is closed (the encoder's settings in
    ``lfplay.asset.video``): the frames of the GOP of keyframe k are k up to the next keyframe,
    decoded from k's packets alone, so a seek to frame i decodes from the keyframe at or before
    i. A packet whose CRC-32 differs from the manifest's is refused (HTTP 500), as the Player
    refuses to show such a frame."""

    CODECS = ("h264",)

    def __init__(self, asset):
        from lfplay.asset.video import VideoReader, av

        self.asset = asset
        self.info_ = asset.color_video
        self.reader = VideoReader(asset.video_source("color"), self.info_, "color", threads=1)  # its index only
        self.lock = threading.Lock()
        c, s = self.reader._open()  # the same opening as the Player's decoder (pinned files included)
        try:
            extra = bytes(s.codec_context.extradata or b"")
        finally:
            c.close()
        if len(extra) < 4 or extra[0] != 1:
            raise ValueError("no avcC extradata")
        self.description = extra
        self.codec = "avc1.%02X%02X%02X" % (extra[1], extra[2], extra[3])
        self._av = av

    @classmethod
    def of(cls, asset) -> "BrowserVideo | None":
        """The asset's browser-decodable colour stream, or None (a static, PNG/EXR, grouped,
        non-H.264 or unreadable asset: the page fetches decoded colour instead)."""
        v = asset.color_video
        if v is None or asset.groups is not None or v.get("codec") not in cls.CODECS:
            return None
        try:
            return cls(asset)
        except Exception:  # no PyAV, an odd file: the server-decoded path serves it
            return None

    def info(self) -> dict:
        """The page's ``scene.video``: codec string and base64 ``avcC``, the coded size, the
        pixel format and Y'CbCr matrix/range, the frames readable and the keyframes (display
        indices, ascending), the atlas columns."""
        import base64

        r, v = self.reader, self.info_
        return {"codec": self.codec, "description": base64.b64encode(self.description).decode("ascii"),
                "width": int(v["width"]), "height": int(v["height"]), "pix_fmt": v["pix_fmt"],
                "color_matrix": v.get("color_matrix", "bt709"), "color_range": v.get("color_range", "full"),
                "frames": int(r.readable), "keys": [int(k) for k in r.keys], "columns": int(self.asset.columns)}

    def gop_bytes(self, key: int) -> bytes:
        """``/api/gop/K``: uint32 LE n, n bytes of JSON ``[[frame, key (0/1), size], ...]`` (decode
        order), then the packets' bytes one after another."""
        from lfplay.errors import Error

        r = self.reader
        if key not in r.keys:
            raise KeyError(f"frame {key} is not a keyframe")
        nxt = min([k for k in r.keys if k > key], default=r.readable)
        if any(i in r.bad for i in range(key, nxt)):
            raise Error(f"{r.path}: frames {key} to {nxt - 1} are damaged")
        with self.lock:
            packets = self._demux(key, nxt)
        got = sorted(i for i, _, _ in packets)
        if got != list(range(key, nxt)):
            raise Error(f"{r.path}: GOP {key}: packets of frames {got}, expected {key} to {nxt - 1}")
        for i, _, data in packets:
            if r.crc and zlib.crc32(data) != r.crc[i] or i in r.bad:
                raise Error(f"{r.path}: frame {i}: the packet's checksum differs from the manifest's")
        head = json.dumps([[i, int(k), len(d)] for i, k, d in packets]).encode()
        return b"".join([len(head).to_bytes(4, "little"), head] + [d for _, _, d in packets])

    def _demux(self, key: int, nxt: int) -> list:
        a = self._av()
        r = self.reader
        for seek in (key > 0, False):
            c, s = r._open()
            try:
                if seek:
                    try:
                        c.seek(r.pts[key], stream=s, backward=True, any_frame=False)
                    except (a.FFmpegError, OSError, ValueError):
                        continue
                out, started = [], False
                for p in c.demux(s):
                    if p.pts is None or p.size == 0:
                        continue
                    i = r._frame_of(p.pts)
                    if not started:
                        if i != key:
                            if i > key:
                                break  # the seek went past: demux from the start
                            continue
                        started = True
                    elif p.is_keyframe and i >= nxt or len(out) > nxt - key:
                        break
                    if key <= i < nxt:
                        out.append((i, bool(p.is_keyframe), bytes(p)))
                if started:
                    return out
            except a.FFmpegError:
                pass
            finally:
                c.close()
        return []
