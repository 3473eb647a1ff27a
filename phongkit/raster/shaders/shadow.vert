// One face of a light's shadow map: a 90-degree perspective along +-axis from the light
// (point, spot, area), or an orthographic view along a directional light.
in vec3 in_position;

uniform bool directional;
uniform vec3 light_position;
uniform int axis;
uniform float side;          // +1 or -1: which way along the axis
uniform vec4 scene_sphere;   // centre, radius
uniform vec3 light_direction, light_u, light_v;
uniform vec4 window;         // directional: (u0, v0, u1, v1) across the light

out vec3 q;  // from the light (or the scene's centre) to the vertex

void main() {
    if (directional) {
        q = in_position - scene_sphere.xyz;
        vec2 uv = vec2(dot(q, light_u), dot(q, light_v));
        gl_Position = vec4(2.0 * (uv - window.xy) / (window.zw - window.xy) - 1.0, 0.0, 1.0);
    } else {
        q = in_position - light_position;
        // z = 0: no near or far plane; the nearest surface wins by min-blending.
        gl_Position = vec4(q[(axis + 1) % 3], q[(axis + 2) % 3], 0.0, side * q[axis]);
    }
}
