// The distance to the light (or the depth along a directional light's direction).
in vec3 q;
uniform bool directional;
uniform vec3 light_direction;
out float distance_to_light;

void main() {
    distance_to_light = directional ? dot(q, light_direction) : length(q);
}
