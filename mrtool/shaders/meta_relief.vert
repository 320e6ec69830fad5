#version 300 es
// mrtool meta-relief runtime: vertex shader (WebGL2 / GLSL ES 3.00). See docs/runtime.md.
//
// Attributes, world space (right-handed, z up), one set per vertex:
//   aPosition  world position
//   aUV        texture coordinates (s right, t up), before uTile is applied
//   aTangent   dP/ds in world units per texture unit (NOT normalised: its length sets the relief's
//              physical depth on the surface)
//   aBitangent dP/dt, likewise
//   aNormal    unit outward normal
// The fragment shader gets them interpolated (perspective-correct) and does the rest.

precision highp float;

in vec3 aPosition;
in vec2 aUV;
in vec3 aTangent;
in vec3 aBitangent;
in vec3 aNormal;

uniform mat4 uViewProj;  // projection * view, world -> clip

out vec3 vPos;
out vec2 vUV;
out vec3 vT;
out vec3 vB;
out vec3 vN;

void main() {
    vPos = aPosition;
    vUV = aUV;
    vT = aTangent;
    vB = aBitangent;
    vN = aNormal;
    gl_Position = uViewProj * vec4(aPosition, 1.0);
}
