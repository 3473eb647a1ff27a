// ===================================================================================
// phongkit's interface for your fragment shader (`phongkit render SCENE -t raster
// --shader YOURS.frag`). phongkit puts this, its model's helpers (model.glsl) and the
// line `#version 330 core` in front of your file: leave #version out of it.
//
// Per fragment, in world space (interpolated from the polygon's vertices):
in vec3 world_position;   // x, the surface point
in vec3 world_normal;     // the interpolated vertex normal: normalize() it to get n
flat in vec3 kd;          // diffuse reflectance k_d (linear RGB)
flat in vec3 ks;          // specular reflectance k_s
flat in vec3 ka;          // ambient reflectance k_a
flat in vec3 Le;          // radiance an area light's shape emits from its front (else 0)
flat in float alpha;      // shininess (the phong BSDF's exponent)
//
// Uniforms:      vec3 ambient_intensity   I_a
//                int  light_count         lights 0 .. light_count - 1
// Functions:     vec3 view_vector(vec3 x)              v, unit, from x to the camera
//                vec3 light_vector(int i, vec3 x)      l, unit, from x to light i
//                vec3 light_irradiance(int i, vec3 x, vec3 n)
//                     E_l V_l: light i's irradiance at x at normal incidence (I/d^2, times
//                     a spot's falloff or an area light's cosine; a directional light's
//                     irradiance), times the shadow map's verdict when --shadows is on
//
// Write the linear radiance leaving x towards the camera (not sRGB; no tone mapping):
layout(location = 0) out vec4 radiance;  // radiance = vec4(L, 1.0);
//
// phongkit compares it with local_phong at the pixel centres (phongkit.raster.user_shader).
// ===================================================================================
#line 1 1
