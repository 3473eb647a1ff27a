// The local model of local_phong's physical form with the modified Phong BRDF
// (docs/design.md 3.1, 3.2), as a student would write it against phongkit's interface:
//
//     L = Le + ka Ia + sum_l f_r(l, v) max(0, n.l) E_l
//     f_r = kd / pi + ks (alpha + 2) / (2 pi) max(0, r.v)^alpha,   r = 2 (n.l) n - l
//
// One-sided: a surface seen from behind, or lit from behind, reflects nothing.
void main() {
    vec3 x = world_position;
    vec3 n = normalize(world_normal);
    vec3 v = view_vector(x);
    float n_dot_v = dot(n, v);

    vec3 L = ka * ambient_intensity;
    if (n_dot_v > 0.0)
        L += Le;
    for (int i = 0; i < light_count; ++i) {
        vec3 l = light_vector(i, x);
        float n_dot_l = dot(n, l);
        if (n_dot_v <= 0.0 || n_dot_l <= 0.0)
            continue;
        vec3 r = reflect(-l, n);  // 2 (n.l) n - l: l mirrored about n
        float r_dot_v = max(dot(r, v), 0.0);
        vec3 f_r = kd / PI + ks * (alpha + 2.0) / (2.0 * PI) * pow(r_dot_v, alpha);
        L += f_r * n_dot_l * light_irradiance(i, x, n);
    }
    radiance = vec4(L, 1.0);
}
