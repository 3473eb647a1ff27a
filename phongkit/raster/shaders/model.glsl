// phongkit's local model in GLSL: what local_phong computes per camera ray
// (docs/design.md 3.2), per vertex or per fragment. Included after the #version line
// and the #defines MAX_LIGHTS and SHADING by phongkit/raster/pipeline.py.

#define POINT 0
#define SPOT 1
#define DIRECTIONAL 2
#define AREA 3
#define PI 3.14159265358979323846
#define INV_PI 0.31830988618379067154

// ---------------- the scene's settings (uniforms) ----------------
uniform int pk_form;                 // 0 physical, 1 classic, 2 flat (L = kd)
uniform vec3 ambient_intensity;      // I_a (local_phong's ambient plus every Ia_KEY)
uniform float pk_kc, pk_kl, pk_kq;   // classic attenuation 1 / (kc + kl d + kq d^2)
uniform bool pk_hide_emitters;
uniform bool pk_orthographic;
uniform vec3 pk_eye;                 // camera position (perspective)
uniform vec3 pk_forward;             // viewing direction (orthographic: v = -forward)

uniform int light_count;
uniform int pk_light_kind[MAX_LIGHTS];
uniform vec3 pk_light_position[MAX_LIGHTS];
uniform vec3 pk_light_direction[MAX_LIGHTS];   // spot axis | travel direction | area normal
uniform vec3 pk_light_intensity[MAX_LIGHTS];   // I | E | L_e A
uniform vec4 pk_light_spot[MAX_LIGHTS];        // cos cutoff, cutoff, cos beam, 1/transition
uniform mat3 pk_light_frame[MAX_LIGHTS];       // spot: world -> light space
uniform vec3 pk_light_diffuse_scale[MAX_LIGHTS];   // Id_l / I_l (classic)
uniform vec3 pk_light_specular_scale[MAX_LIGHTS];  // Is_l / I_l (classic)

// ---------------- shadow maps: one atlas row per light ----------------
// Point, spot and area lights: six N x N tiles (a cube map of the distance to the light,
// face = 2 axis + (negative side)); directional lights: one orthographic tile of the depth
// along the light's direction over the window (u0, v0, u1, v1) across the light that the
// camera sees (fitted to the visible surface each frame: the texels go where they show).
uniform bool pk_shadows;
uniform sampler2D pk_shadow_atlas;
uniform int pk_shadow_size;
uniform vec4 pk_scene_sphere;                  // centre, radius
uniform vec3 pk_light_u[MAX_LIGHTS];           // directional: basis across the light
uniform vec3 pk_light_v[MAX_LIGHTS];
uniform vec4 pk_light_window[MAX_LIGHTS];

// ---------------- geometry of one light ----------------

vec3 view_vector(vec3 p) {
    return pk_orthographic ? -pk_forward : normalize(pk_eye - p);
}

vec3 light_vector(int i, vec3 p) {
    return pk_light_kind[i] == DIRECTIONAL ? -pk_light_direction[i]
                                           : normalize(pk_light_position[i] - p);
}

float light_distance(int i, vec3 p) {
    return pk_light_kind[i] == DIRECTIONAL ? 0.0 : length(pk_light_position[i] - p);
}

// acos to float precision (Cephes' acosf): the GLSL built-in is only good to ~1e-4 rad
// on llvmpipe, and a spot's falloff (cutoff - acos(cos theta)) / transition subtracts it
// from a nearby angle.
float asin_small(float z) {  // |z| <= 0.5
    float z2 = z * z;
    return ((((4.2163199048e-2 * z2 + 2.4181311049e-2) * z2 + 4.5470025998e-2) * z2
             + 7.4953002686e-2) * z2 + 1.6666752422e-1) * z2 * z + z;
}

float accurate_acos(float x) {
    if (x > 0.5)
        return 2.0 * asin_small(sqrt(0.5 * (1.0 - x)));
    if (x < -0.5)
        return PI - 2.0 * asin_small(sqrt(0.5 * (1.0 + x)));
    return 0.5 * PI - asin_small(x);
}

// E_l: the light's irradiance at p at normal incidence, unoccluded (Mitsuba's
// Emitter.sample_direction; an area light collapsed to its centre).
vec3 unshadowed_irradiance(int i, vec3 p) {
    int kind = pk_light_kind[i];
    vec3 I = pk_light_intensity[i];
    if (kind == DIRECTIONAL)
        return I;
    vec3 l = light_vector(i, p);
    float d = light_distance(i, p);
    float inv_d2 = 1.0 / (d * d);
    if (kind == SPOT) {
        vec4 s = pk_light_spot[i];
        float cos_theta = normalize(pk_light_frame[i] * -l).z;
        float falloff = cos_theta >= s.z ? 1.0 : (s.y - accurate_acos(cos_theta)) * s.w;
        return cos_theta > s.x ? I * (falloff * inv_d2) : vec3(0.0);
    }
    if (kind == AREA)
        return I * (max(dot(pk_light_direction[i], -l), 0.0) * inv_d2);
    return I * inv_d2;
}

// V_l from the shadow map: 1 lit, 0 in shadow. The bias is in texel widths,
// 0.5 + tan(theta), so it scales with the map and the surface's slope to the light.
float visibility(int i, vec3 p, vec3 n) {
    if (!pk_shadows)
        return 1.0;
    int N = pk_shadow_size;
    vec3 l = light_vector(i, p);
    float c = clamp(abs(dot(n, l)), 0.01, 1.0);  // tan(theta) up to 100 at grazing light
    float slope = sqrt(1.0 - c * c) / c;
    vec2 uv;
    ivec2 tile;
    float depth, texel_width;
    if (pk_light_kind[i] == DIRECTIONAL) {
        vec3 q = p - pk_scene_sphere.xyz;
        vec4 w = pk_light_window[i];
        uv = 2.0 * (vec2(dot(q, pk_light_u[i]), dot(q, pk_light_v[i])) - w.xy) / (w.zw - w.xy)
             - 1.0;
        tile = ivec2(0, i * N);
        depth = dot(q, pk_light_direction[i]);
        texel_width = max(w.z - w.x, w.w - w.y) / float(N);
    } else {
        vec3 q = p - pk_light_position[i];
        vec3 a = abs(q);
        int axis = (a.x >= a.y && a.x >= a.z) ? 0 : (a.y >= a.z ? 1 : 2);
        int face = 2 * axis + (q[axis] < 0.0 ? 1 : 0);
        uv = vec2(q[(axis + 1) % 3], q[(axis + 2) % 3]) / a[axis];
        tile = ivec2(face * N, i * N);
        depth = length(q);
        texel_width = depth * 2.0 / float(N);
    }
    ivec2 texel = clamp(ivec2(floor((uv * 0.5 + 0.5) * float(N))), ivec2(0), ivec2(N - 1));
    float stored = texelFetch(pk_shadow_atlas, tile + texel, 0).r;
    return depth <= stored + (0.5 + slope) * texel_width ? 1.0 : 0.0;
}

// E_l V_l: what a user's shader multiplies its BRDF and cosine by.
vec3 light_irradiance(int i, vec3 p, vec3 n) {
    return unshadowed_irradiance(i, p) * visibility(i, p, n);
}

// ---------------- the local model at one point ----------------

struct Terms {
    vec3 ambient, diffuse, specular, emission, direct;
};

// alpha: shininess; flags: lobe (0 phong, 1 blinn) + 2 * twosided.
Terms shade(vec3 p, vec3 n, vec3 kd, vec3 ks, vec3 ka, vec3 Le, float alpha, int flags) {
    Terms t = Terms(vec3(0.0), vec3(0.0), vec3(0.0), vec3(0.0), vec3(0.0));
    if (pk_form == 2) {  // flat: the glColor sphere
        t.diffuse = t.direct = kd;
        return t;
    }
    vec3 v = view_vector(p);
    bool blinn = (flags & 1) != 0;
    // A two-sided surface seen from behind is shaded as its front.
    if ((flags & 2) != 0 && dot(n, v) < 0.0)
        n = -n;
    float cos_i = dot(n, v);
    t.ambient = ka * ambient_intensity;
    if (!pk_hide_emitters && cos_i > 0.0)
        t.emission = Le;
    for (int i = 0; i < light_count; ++i) {
        vec3 l = light_vector(i, p);
        vec3 E = light_irradiance(i, p, n);
        float cos_o = dot(n, l);
        if (!(cos_i > 0.0 && cos_o > 0.0))
            continue;  // one-sided: nothing reflected from or towards the back
        vec3 r = 2.0 * cos_i * n - v;  // v mirrored about n: r.l equals the slides' r.v
        float highlight = blinn ? max(dot(n, normalize(l + v)), 0.0) : max(dot(r, l), 0.0);
        if (pk_form == 0) {  // physical: f_r(l, v) max(0, n.l) E_l
            float lobe = blinn ? (alpha + 8.0) / (8.0 * PI) : (alpha + 2.0) / (2.0 * PI);
            vec3 f_cos = (kd * INV_PI + ks * (lobe * pow(highlight, alpha))) * cos_o;
            vec3 direct = f_cos * E;
            vec3 diffuse = kd * INV_PI * cos_o * E;
            t.direct += direct;
            t.diffuse += diffuse;
            t.specular += direct - diffuse;
        } else {  // classic: a_l(d)/pi [kd max(0,n.l) Id_l + ks max(0,r.v)^alpha Is_l]
            vec3 aI = E;
            if (pk_light_kind[i] != DIRECTIONAL) {
                float d = light_distance(i, p);
                aI = E * (d * d / (pk_kc + pk_kl * d + pk_kq * d * d));
            }
            vec3 diffuse = kd * cos_o * (aI * pk_light_diffuse_scale[i]) * INV_PI;
            vec3 specular = ks * pow(highlight, alpha) * (aI * pk_light_specular_scale[i]) * INV_PI;
            t.diffuse += diffuse;
            t.specular += specular;
            t.direct += diffuse + specular;
        }
    }
    return t;
}
