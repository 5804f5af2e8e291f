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
out float v_specular;
flat out int v_part;
void main() {
    vec4 p = T_cam_obj * vec4(in_position, 1.0);
    v_cam = p.xyz;
    v_normal = mat3(T_cam_obj) * in_normal;
    v_color = in_color;
    v_obj = in_position;
    v_specular = in_specular;
    v_part = in_part;
    gl_Position = projection * p;
}
"""

FRAGMENT = """
#version 330
const int MAX_LIGHTS = 4;
uniform int instance_id;     // 0 = not an annotated instance (table, walls)
uniform float nocs_scale;   // 0: no NOCS map for this object (distractors)
uniform int pattern;         // 0 none, 1 wood, 2 tiles, 3 mottled, 4 stripes
uniform vec3 pattern_color;
uniform float pattern_scale;
uniform vec3 ambient;
uniform int n_lights;
uniform vec3 light_pos[MAX_LIGHTS];   // camera frame
uniform vec3 light_color[MAX_LIGHTS];
in vec3 v_cam;
in vec3 v_normal;
in vec3 v_color;
in vec3 v_obj;
in float v_specular;
flat in int v_part;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
layout(location = 2) out int out_id;
layout(location = 3) out vec4 out_nocs;

float hash(vec3 p) {
    p = fract(p * 0.3183099 + vec3(0.1, 0.2, 0.3));
    p *= 17.0;
    return fract(p.x * p.y * p.z * (p.x + p.y + p.z));
}
float value_noise(vec3 x) {
    vec3 i = floor(x);
    vec3 f = fract(x);
    f = f * f * (3.0 - 2.0 * f);
    return mix(mix(mix(hash(i), hash(i + vec3(1, 0, 0)), f.x),
                   mix(hash(i + vec3(0, 1, 0)), hash(i + vec3(1, 1, 0)), f.x), f.y),
               mix(mix(hash(i + vec3(0, 0, 1)), hash(i + vec3(1, 0, 1)), f.x),
                   mix(hash(i + vec3(0, 1, 1)), hash(i + vec3(1, 1, 1)), f.x), f.y), f.z);
}
float fbm(vec3 x) {
    return 0.5 * value_noise(x) + 0.25 * value_noise(2.03 * x) + 0.125 * value_noise(4.01 * x);
}
vec3 albedo() {
    vec3 p = v_obj * pattern_scale;
    if (pattern == 1) {
        float grain = sin(p.x * 6.0 + 4.0 * fbm(p * vec3(0.6, 2.0, 2.0)));
        return mix(v_color, pattern_color, 0.5 + 0.5 * grain);
    } else if (pattern == 2) {
        vec2 cell = floor(p.xz);
        vec2 f = fract(p.xz);
        float grout = step(0.94, max(f.x, f.y));
        vec3 tile = mix(v_color, pattern_color, 0.35 * hash(vec3(cell, 0.0)));
        return mix(tile, pattern_color * 0.6, grout);
    } else if (pattern == 3) {
        return mix(v_color, pattern_color, fbm(p));
    } else if (pattern == 4) {
        return mix(v_color, pattern_color, step(0.5, fract(p.y)));
    }
    return v_color;
}
void main() {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(-v_cam);
    if (dot(n, view) < 0.0) n = -n;
    vec3 base = albedo();
    vec3 c = ambient * base;
    for (int i = 0; i < n_lights; ++i) {
        vec3 l = light_pos[i] - v_cam;
        float d2 = dot(l, l);
        l = normalize(l);
        float diff = max(dot(n, l), 0.0);
        vec3 h = normalize(l + view);
        float spec = v_specular * pow(max(dot(n, h), 0.0), 48.0);
        c += light_color[i] * (diff * base + spec) / (1.0 + 0.5 * d2);
    }
    out_color = vec4(clamp(c, 0.0, 1.0), 1.0);
    out_depth = v_cam.z;
    out_id = instance_id > 0 ? instance_id * 16 + v_part : 0;
    out_nocs = (instance_id > 0 && nocs_scale > 0.0) ? vec4(v_obj * nocs_scale, 1.0) : vec4(0.0);
}
"""
