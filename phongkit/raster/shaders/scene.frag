// Writes the image, its terms (local_phong's AOVs) and what validation needs: the
// world position and (shape id, face id, bits of the lights the shadow map lets through).
in vec3 world_position;
in vec3 world_normal;
flat in vec3 kd;
flat in vec3 ks;
flat in vec3 ka;
flat in vec3 Le;
flat in float alpha;
flat in int pk_flags;
flat in vec2 pk_ids;
in vec3 pk_ambient;
in vec3 pk_diffuse;
in vec3 pk_specular;
in vec3 pk_emission;
in vec3 pk_direct;

layout(location = 0) out vec4 out_image;
layout(location = 1) out vec4 out_ambient;
layout(location = 2) out vec4 out_diffuse;
layout(location = 3) out vec4 out_specular;
layout(location = 4) out vec4 out_emission;
layout(location = 5) out vec4 out_position;
layout(location = 6) out vec4 out_ids;

void main() {
    vec3 n = normalize(world_normal);
#if SHADING == SHADING_PHONG
    Terms t = shade(world_position, n, kd, ks, ka, Le, alpha, pk_flags);
#else
    Terms t = Terms(pk_ambient, pk_diffuse, pk_specular, pk_emission, pk_direct);
#endif
    // L = Le + ka Ia + sum_l V_l (diffuse_l + specular_l), in local_phong's order.
    out_image = vec4(t.emission + t.ambient + t.direct, 1.0);
    out_ambient = vec4(t.ambient, 1.0);
    out_diffuse = vec4(t.diffuse, 1.0);
    out_specular = vec4(t.specular, 1.0);
    out_emission = vec4(t.emission, 1.0);
    out_position = vec4(world_position, 1.0);
    float lit = 0.0;
    for (int i = 0; i < light_count; ++i)
        lit += visibility(i, world_position, n) * exp2(float(i));
    out_ids = vec4(pk_ids, lit, 1.0);
}
