"""Headless OpenGL renderer (moderngl + EGL): colour, metric depth, instance ids, NOCS map.

One draw pass writes four render targets, so the annotations match the image pixel for
pixel. Projection follows OpenCV intrinsics exactly: pixel ``(u, v)`` of the output arrays
is the pixel OpenCV's ``K`` maps a camera-frame point to, with pixel centres at integers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from cass.render.shaders import FRAGMENT, VERTEX
from cass.shapes.mesh import Shape

__all__ = ["Renderer", "RenderItem", "Light", "Frame", "opencv_projection", "vertex_normals"]

MAX_LIGHTS = 2  # must match the shader's constant
PART_BITS = 4  # the id target holds instance_id * 16 + part


@dataclass
class Light:
    """A point light; ``position`` in the camera frame (metres), ``color`` linear RGB."""

    position: np.ndarray
    color: np.ndarray


@dataclass
class RenderItem:
    """One mesh to draw.

    Attributes:
        shape: the mesh, in its own (canonical) frame.
        T_cam_obj: ``(4, 4)`` rigid transform object -> camera (OpenCV), metres.
        instance_id: > 0 for objects that get ids in the mask (1..254); 0 for background.
        nocs: whether the object writes NOCS coordinates (annotated categories only).
        texture: optional ``(S, S, 3)`` uint8 RGB albedo, mapped planarly (by the dominant
            axis of the object-space normal) and multiplied with the vertex colours;
            uploaded once per ``shape.key``.
        texture_scale: texture repeats per metre.
        texture_key: cache key of the texture (default ``shape.key``); items that share a
            texture share a key, so it is uploaded once.
    """

    shape: Shape
    T_cam_obj: np.ndarray
    instance_id: int = 0
    nocs: bool = False
    texture: np.ndarray | None = None
    texture_scale: float = 1.0
    texture_key: str | None = None


@dataclass
class Frame:
    """Raw render output, all ``(H, W, ...)`` in OpenCV row order (row 0 at the top).

    Attributes:
        color: ``(H, W, 3)`` uint8 RGB.
        depth: ``(H, W)`` float32 metric z; 0 where nothing was drawn.
        incidence: ``(H, W)`` float32 |cos| of the angle between surface normal and view ray.
        instance: ``(H, W)`` int32 instance id; 0 = none.
        part: ``(H, W)`` int32 part label of the instance pixel.
        nocs: ``(H, W, 3)`` float32 NOCS coordinates in [-0.5, 0.5].
        nocs_valid: ``(H, W)`` bool, True where an annotated object wrote NOCS.
    """

    color: np.ndarray
    depth: np.ndarray
    incidence: np.ndarray
    instance: np.ndarray
    part: np.ndarray
    nocs: np.ndarray
    nocs_valid: np.ndarray = field(repr=False)


def opencv_projection(K: np.ndarray, width: int, height: int, near: float, far: float):
    """``(4, 4)`` clip matrix for OpenCV-frame points (x right, y down, z forward).

    Maps pixel centres exactly: NDC x = 2 (u + 0.5) / W - 1 with u = fx x / z + cx, and
    likewise NDC y = 2 (v + 0.5) / H - 1, so framebuffer row 0 (GL's first row in memory)
    is image row 0 and read-back needs no flip.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P = np.zeros((4, 4))
    P[0, 0] = 2 * fx / width
    P[0, 2] = 2 * (cx + 0.5) / width - 1
    P[1, 1] = 2 * fy / height
    P[1, 2] = 2 * (cy + 0.5) / height - 1
    P[2, 2] = (far + near) / (far - near)
    P[2, 3] = -2 * far * near / (far - near)
    P[3, 2] = 1.0
    return P


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``(V, 3)`` of a mesh ``(V, 3)``, ``(F, 3)``."""
    tri = vertices[faces].astype(np.float64)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(vn, faces[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return (vn / np.where(norm > 0, norm, 1.0)).astype(np.float32)


class Renderer:
    """Offscreen renderer bound to one image size and one intrinsics matrix.

    Create one per process (EGL contexts are not fork-safe). Uploaded meshes are cached by
    ``Shape.key``, so drawing the same instances in many frames costs one upload.

    Args:
        K: ``(3, 3)`` OpenCV intrinsics.
        width, height: image size in pixels.
        near, far: clipping distances, metres.
    """

    def __init__(
        self,
        K: np.ndarray,
        width: int = 640,
        height: int = 480,
        near: float = 0.05,
        far: float = 20.0,
    ):
        import moderngl

        os.environ.setdefault("LP_NUM_THREADS", "1")
        self.width, self.height = int(width), int(height)
        self.K = np.asarray(K, dtype=np.float64)
        self.ctx = moderngl.create_standalone_context(backend="egl")
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.program = self.ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
        size = (self.width, self.height)
        self._targets = [
            self.ctx.renderbuffer(size, 4, dtype="f1"),
            self.ctx.renderbuffer(size, 2, dtype="f4"),
            self.ctx.renderbuffer(size, 1, dtype="i4"),
            self.ctx.renderbuffer(size, 4, dtype="f4"),  # f2 would need a slow conversion
        ]
        self.fbo = self.ctx.framebuffer(self._targets, self.ctx.depth_renderbuffer(size))
        self.projection = opencv_projection(self.K, self.width, self.height, near, far)
        self._meshes: dict[str, object] = {}
        self._textures: dict[str, object] = {}
        self.program["albedo_map"].value = 0

    def _vao(self, shape: Shape):
        vao = self._meshes.get(shape.key)
        if vao is None:
            normals = vertex_normals(shape.vertices, shape.faces)
            data = np.concatenate(
                [shape.vertices, normals, shape.colors, shape.specular[:, None]], axis=1
            ).astype("f4")
            vbo = self.ctx.buffer(data.tobytes())
            pbo = self.ctx.buffer(shape.parts.astype("i4").tobytes())
            ibo = self.ctx.buffer(shape.faces.astype("i4").tobytes())
            vao = self.ctx.vertex_array(
                self.program,
                [
                    (vbo, "3f 3f 3f 1f", "in_position", "in_normal", "in_color", "in_specular"),
                    (pbo, "1i", "in_part"),
                ],
                index_buffer=ibo,
                index_element_size=4,
            )
            self._meshes[shape.key] = vao
        return vao

    def _texture(self, key: str, image: np.ndarray):
        tex = self._textures.get(key)
        if tex is None:
            img = np.ascontiguousarray(image, dtype=np.uint8)
            tex = self.ctx.texture((img.shape[1], img.shape[0]), 3, img.tobytes())
            tex.repeat_x = tex.repeat_y = True
            tex.build_mipmaps()
            self._textures[key] = tex
        return tex

    def forget(self, prefix: str = "") -> None:
        """Release the meshes/textures whose ``Shape.key`` starts with ``prefix`` (all: "")."""
        for cache in (self._meshes, self._textures):
            for key in [k for k in cache if k.startswith(prefix)]:
                cache.pop(key).release()

    def render(self, items: list[RenderItem], lights: list[Light], ambient: np.ndarray) -> Frame:
        """Draw ``items`` and read back every target as a :class:`Frame`."""
        if len(lights) > MAX_LIGHTS:
            raise ValueError(f"at most {MAX_LIGHTS} lights, got {len(lights)}")
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        prog = self.program
        prog["projection"].write(self.projection.T.astype("f4").tobytes())
        prog["ambient"].value = tuple(float(a) for a in ambient)
        pos = np.zeros((MAX_LIGHTS, 3), "f4")
        col = np.zeros((MAX_LIGHTS, 3), "f4")
        for i, light in enumerate(lights):
            pos[i], col[i] = light.position, light.color
        prog["light_pos"].write(pos.tobytes())
        prog["light_color"].write(col.tobytes())
        for item in items:
            size = item.shape.size
            prog["T_cam_obj"].write(np.asarray(item.T_cam_obj, "f4").T.tobytes())
            prog["instance_id"].value = int(item.instance_id)
            prog["nocs_scale"].value = float(1.0 / np.linalg.norm(size)) if item.nocs else 0.0
            prog["textured"].value = item.texture is not None
            if item.texture is not None:
                self._texture(item.texture_key or item.shape.key, item.texture).use(0)
                prog["texture_scale"].value = float(item.texture_scale)
            self._vao(item.shape).render()
        return self._read()

    def _read(self) -> Frame:
        h, w = self.height, self.width

        def read(attachment: int, components: int, dtype: str) -> np.ndarray:
            raw = self.fbo.read(components=components, attachment=attachment, dtype=dtype)
            arr = np.frombuffer(raw, dtype=np.dtype(dtype.replace("f1", "u1")))
            return arr.reshape(h, w, components)

        color = read(0, 3, "f1")
        depth_cos = read(1, 2, "f4")
        ids = read(2, 1, "i4")[..., 0]
        nocs = read(3, 4, "f4")
        return Frame(  # read-only views of the read-back buffers: no copies
            color=color,
            depth=depth_cos[..., 0],
            incidence=depth_cos[..., 1],
            instance=ids >> PART_BITS,
            part=ids & ((1 << PART_BITS) - 1),
            nocs=nocs[..., :3],
            nocs_valid=nocs[..., 3] > 0.5,
        )

    def release(self) -> None:
        """Free GPU resources (the context goes with the process otherwise)."""
        self.forget()
        self.fbo.release()
        self.ctx.release()
