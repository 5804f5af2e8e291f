"""GLSL sources of the one-pass renderer: colour, metric depth, instance id and NOCS map."""

VERTEX = """
#version 330
uniform mat4 T_cam_obj;      // object -> OpenCV camera, metric
uniform mat4 projection;     // OpenCV camera -> clip (handles the y/z flip)
uniform float nocs_scale;    // 1 / box diagonal: object coords -> NOCS coords
in vec3 in_position;
in vec3 in_normal;
in vec3 in_color;
in float in_specular;
in int in_part;
out vec3 v_cam;
out vec3 v_normal;
out vec3 v_color;
out vec3 v_obj;
out vec3 v_obj_normal;
out float v_specular;
flat out int v_part;
void main() {
    vec4 p = T_cam_obj * vec4(in_position, 1.0);
    v_cam = p.xyz;
    v_normal = mat3(T_cam_obj) * in_normal;
    v_color = in_color;
    v_obj = in_position;
    v_obj_normal = in_normal;
    v_specular = in_specular;
    v_part = in_part;
    gl_Position = projection * p;
}
"""

FRAGMENT = """
#version 330
const int MAX_LIGHTS = 2;  // a compile-time bound: dynamic loops are slow on llvmpipe
uniform int instance_id;     // 0 = not an annotated instance (table, walls)
uniform float nocs_scale;   // 0: no NOCS map for this object (distractors)
uniform bool textured;      // planar-mapped albedo texture (background surfaces)
uniform sampler2D albedo_map;
uniform float texture_scale; // texture repeats per metre
uniform vec3 ambient;
uniform vec3 light_pos[MAX_LIGHTS];   // camera frame
uniform vec3 light_color[MAX_LIGHTS];
in vec3 v_cam;
in vec3 v_normal;
in vec3 v_color;
in vec3 v_obj;
in vec3 v_obj_normal;
in float v_specular;
flat in int v_part;
layout(location = 0) out vec4 out_color;
layout(location = 1) out vec2 out_depth;  // metric z, |cos| of the incidence angle
layout(location = 2) out int out_id;
layout(location = 3) out vec4 out_nocs;

vec3 albedo() {
    if (!textured) return v_color;
    vec3 a = abs(v_obj_normal);
    vec2 uv = a.y > 0.5 ? v_obj.xz : (a.x > 0.5 ? v_obj.zy : v_obj.xy);
    return v_color * texture(albedo_map, uv * texture_scale).rgb;
}
void main() {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(-v_cam);
    if (dot(n, view) < 0.0) n = -n;
    vec3 base = albedo();
    vec3 c = ambient * base;
    for (int i = 0; i < MAX_LIGHTS; ++i) {
        vec3 l = light_pos[i] - v_cam;
        float d2 = dot(l, l);
        l = normalize(l);
        float diff = max(dot(n, l), 0.0);
        vec3 h = normalize(l + view);
        float sh = max(dot(n, h), 0.0);  // sh^32 by squaring: pow() is slow on llvmpipe
        sh *= sh; sh *= sh; sh *= sh; sh *= sh; sh *= sh;
        float spec = v_specular * sh;
        c += light_color[i] * (diff * base + spec) / (1.0 + 0.5 * d2);
    }
    out_color = vec4(clamp(c, 0.0, 1.0), 1.0);
    out_depth = vec2(v_cam.z, abs(dot(n, view)));
    out_id = instance_id > 0 ? instance_id * 16 + v_part : 0;
    out_nocs = (instance_id > 0 && nocs_scale > 0.0) ? vec4(v_obj * nocs_scale, 1.0) : vec4(0.0);
}
"""
