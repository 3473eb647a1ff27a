// Transforms the scene's triangles and, for Gouraud and flat shading, evaluates the
// model per vertex (flat: at the face's centroid with its face normal).
in vec3 in_position;
in vec3 in_normal;
in vec3 in_face_normal;
in vec3 in_centroid;
in vec3 in_kd;
in vec3 in_ks;
in vec3 in_ka;
in vec3 in_Le;
in vec4 in_material;  // alpha, lobe + 2 twosided, shape id, face id

uniform mat4 pk_view_projection;

out vec3 world_position;
out vec3 world_normal;
flat out vec3 kd;
flat out vec3 ks;
flat out vec3 ka;
flat out vec3 Le;
flat out float alpha;
flat out int pk_flags;
flat out vec2 pk_ids;
out vec3 pk_ambient;
out vec3 pk_diffuse;
out vec3 pk_specular;
out vec3 pk_emission;
out vec3 pk_direct;

void main() {
    gl_Position = pk_view_projection * vec4(in_position, 1.0);
    world_position = in_position;
    world_normal = in_normal;
    kd = in_kd;
    ks = in_ks;
    ka = in_ka;
    Le = in_Le;
    alpha = in_material.x;
    pk_flags = int(in_material.y);
    pk_ids = in_material.zw;
#if SHADING != SHADING_PHONG
#if SHADING == SHADING_FLAT
    Terms t = shade(in_centroid, in_face_normal, in_kd, in_ks, in_ka, in_Le, alpha, pk_flags);
#else
    Terms t = shade(in_position, in_normal, in_kd, in_ks, in_ka, in_Le, alpha, pk_flags);
#endif
    pk_ambient = t.ambient;
    pk_diffuse = t.diffuse;
    pk_specular = t.specular;
    pk_emission = t.emission;
    pk_direct = t.direct;
#endif
}
